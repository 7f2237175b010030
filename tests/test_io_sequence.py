"""Round trips of ``Sequence`` through both layouts, against known truth."""

from __future__ import annotations

import json
import pickle

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from rgbde.events import EVENT_DTYPE, make_events
from rgbde.geometry import CameraModel, pose_from_rotvec_translation
from rgbde.io import (
    H5EventSource,
    H5Frames,
    H5SequenceWriter,
    InMemoryEvents,
    Sequence,
    load_sequence,
    save_sequence,
    sequence_stats,
)
from rgbde.io import h5_layout
from rgbde.io.paper_layout import camera_from_paper

N, H, W = 5, 48, 64
SENSOR = (346, 260)
N_EVENTS = 2000


def make_events_with_gap(rng, n=N_EVENTS):
    """Sorted events over ~200 ms with duplicate timestamps and an empty 70 ms gap."""
    t = np.sort(np.concatenate([rng.integers(0, 50_000, n // 2), rng.integers(120_000, 200_000, n - n // 2)]))
    t[10:20] = t[10]  # ties
    t += 1_000_123  # an offset not on a millisecond boundary
    return make_events(rng.integers(0, SENSOR[0], n), rng.integers(0, SENSOR[1], n), t, rng.choice([-1, 1], n))


def make_sequence(seed: int = 0, *, aps: bool = True) -> Sequence:
    rng = np.random.default_rng(seed)
    rgb_camera = CameraModel(W, H, 60.0, 61.0, 31.5, 23.5, "5", (0.1, -0.01, 0.0, 0.0, 0.0))
    event_camera = CameraModel(*SENSOR, 250.0, 251.0, 172.0, 130.0, "rational", tuple(rng.normal(0, 0.01, 8)))
    depth_mm = rng.integers(0, 3000, (N, H, W))
    depth_mm[:, :4, :4] = 0  # missing depth
    T_rgb_obj = pose_from_rotvec_translation(rng.normal(0, 1, (N, 3)), rng.normal(0, 0.1, (N, 3)) + [0, 0, 0.6])
    aps_t = np.array([1_000_500, 1_040_000, 1_150_000])
    return Sequence(
        rgb=rng.integers(0, 256, (N, H, W, 3), dtype=np.uint8),
        depth=(depth_mm / 1000).astype(np.float32),
        frame_t_us=1_000_000 + np.arange(N, dtype=np.int64) * 33_333,
        events=make_events_with_gap(rng),
        rgb_camera=rgb_camera,
        event_camera=event_camera,
        T_event_rgb=pose_from_rotvec_translation(np.array([0.01, -0.02, 0.03]), np.array([0.0523, 0.0011, -0.0027])),
        T_rgb_obj=T_rgb_obj,
        aps=rng.integers(0, 256, (3, SENSOR[1], SENSOR[0]), dtype=np.uint8) if aps else None,
        aps_t_us=aps_t if aps else None,
        meta={"object": "duck", "sync_offset_frames": 3, "seed": seed},
    )


def assert_bit_equal(a, b):
    a, b = np.asarray(a), np.asarray(b)
    assert a.dtype == b.dtype and a.shape == b.shape
    assert a.tobytes() == b.tobytes()


def assert_same_sequence(got: Sequence, want: Sequence):
    assert_bit_equal(got.event_array(), want.event_array())
    assert_bit_equal(got.T_rgb_obj, want.T_rgb_obj)
    assert_bit_equal(got.T_event_rgb, want.T_event_rgb)
    assert_bit_equal(got.frame_t_us, want.frame_t_us)
    assert_bit_equal(np.asarray(got.rgb), want.rgb)
    assert_bit_equal(np.asarray(got.depth), want.depth)
    assert_bit_equal(np.asarray(got.aps), want.aps)
    assert_bit_equal(got.aps_t_us, want.aps_t_us)
    assert got.rgb_camera == want.rgb_camera
    assert got.event_camera == want.event_camera
    assert got.meta == want.meta


@pytest.fixture
def seq():
    return make_sequence()


# --------------------------------------------------------------------------- round trips


@pytest.mark.parametrize("layout, name", [("h5", "seq.h5"), ("paper", "seq_folder")])
def test_round_trip_is_exact(tmp_path, seq, layout, name):
    before = seq.in_memory()
    save_sequence(seq, tmp_path / name, layout=layout)
    with load_sequence(tmp_path / name) as got:
        got.validate()
        assert_same_sequence(got, seq)
    assert_same_sequence(seq, before)  # writing did not touch the caller's arrays


def test_layout_inferred_from_path(tmp_path, seq):
    save_sequence(seq, tmp_path / "a.h5")
    save_sequence(seq, tmp_path / "b")
    assert (tmp_path / "a.h5").is_file()
    assert (tmp_path / "b" / "frames.npz").is_file()


def test_h5_lazy_and_eager(tmp_path, seq):
    save_sequence(seq, tmp_path / "s.h5")
    lazy = load_sequence(tmp_path / "s.h5")
    assert isinstance(lazy.events, H5EventSource)
    assert isinstance(lazy.rgb, H5Frames)
    rgb2, depth2 = lazy.frame(2)
    assert_bit_equal(rgb2, seq.rgb[2])
    assert_bit_equal(depth2, seq.depth[2])
    assert_bit_equal(lazy.rgb[-1], seq.rgb[-1])
    assert_bit_equal(lazy.depth[1:3], seq.depth[1:3])
    lazy.close()
    eager = load_sequence(tmp_path / "s.h5", lazy=False)
    assert isinstance(eager.events, np.ndarray) and isinstance(eager.rgb, np.ndarray)
    assert_same_sequence(eager, seq)


def test_lazy_sequence_converts_to_paper_and_back(tmp_path, seq):
    save_sequence(seq, tmp_path / "s.h5")
    with load_sequence(tmp_path / "s.h5") as lazy:
        save_sequence(lazy, tmp_path / "paper", layout="paper")
    assert_same_sequence(load_sequence(tmp_path / "paper"), seq)


def test_sequence_without_poses_or_aps(tmp_path):
    seq = make_sequence(aps=False)
    seq.T_rgb_obj = None
    for name in ("s.h5", "folder"):
        save_sequence(seq, tmp_path / name)
        got = load_sequence(tmp_path / name)
        assert got.T_rgb_obj is None and got.aps is None and got.aps_t_us is None
        got.close()
    assert not (tmp_path / "folder" / "poses.npy").exists()


# --------------------------------------------------------------------------- the paper's files


def test_paper_files_hold_what_the_paper_says(tmp_path, seq):
    folder = tmp_path / "seq"
    save_sequence(seq, folder, layout="paper")

    # poses.npy: [t (m), rotation vector (deg)] in OpenGL camera axes (y up, z backwards).
    poses = np.load(folder / "poses.npy")
    assert poses.shape == (N, 6)
    T = seq.T_rgb_obj[3]
    flip = np.diag([1.0, -1.0, -1.0])  # written out by hand on purpose: an independent check
    t_gl = flip @ T[:3, 3]
    rotvec_gl_deg = Rotation.from_matrix(flip @ T[:3, :3]).as_rotvec(degrees=True)
    np.testing.assert_allclose(poses[3, :3], t_gl, atol=1e-15)
    np.testing.assert_allclose(poses[3, 3:], rotvec_gl_deg, atol=1e-9)

    # transfo_mat.npy: T_event<-rgb, OpenCV axes, translation in mm.
    transfo = np.load(folder / "transfo_mat.npy")
    np.testing.assert_allclose(transfo[:3, 3], [52.3, 1.1, -2.7], atol=1e-12)
    assert_bit_equal(transfo[:3, :3], seq.T_event_rgb[:3, :3])

    # frames.npz: N x H x W x 4, channels B, G, R, depth [mm]; one array under arr_0.
    with np.load(folder / "frames.npz") as z:
        assert z.files == ["arr_0"]
        frames = z["arr_0"]
    assert frames.shape == (N, H, W, 4) and frames.dtype == np.uint16
    np.testing.assert_array_equal(frames[..., 0], seq.rgb[..., 2])
    np.testing.assert_array_equal(frames[..., 1], seq.rgb[..., 1])
    np.testing.assert_array_equal(frames[..., 2], seq.rgb[..., 0])
    np.testing.assert_array_equal(frames[..., 3], np.rint(seq.depth.astype(np.float64) * 1000))

    # fevents.npz: N x 4 columns [t_us, x, y, p].
    ev = np.load(folder / "fevents.npz")["arr_0"]
    assert ev.shape == (N_EVENTS, 4)
    want = seq.events
    for col, name in enumerate(("t", "x", "y", "p")):
        np.testing.assert_array_equal(ev[:, col], want[name])

    np.testing.assert_array_equal(np.load(folder / "ts_frames.npz")["arr_0"], seq.frame_t_us)
    np.testing.assert_array_equal(np.load(folder / "davis_frame.npz")["arr_0"], seq.aps)
    np.testing.assert_array_equal(np.load(folder / "davis_frame_ts.npz")["arr_0"], seq.aps_t_us)

    cam = json.loads((folder / "camera.json").read_text())
    assert cam == {
        "focalX": 60.0,
        "focalY": 61.0,
        "centerX": 31.5,
        "centerY": 23.5,
        "width": W,
        "height": H,
        "distortion": [0.1, -0.01, 0.0, 0.0, 0.0],
    }
    assert len(json.loads((folder / "dvs.json").read_text())["distortion"]) == 8


def test_reading_4_by_n_events_under_any_key(tmp_path, seq):
    folder = tmp_path / "seq"
    save_sequence(seq, folder, layout="paper")
    ev = np.load(folder / "fevents.npz")["arr_0"]
    np.savez(folder / "fevents.npz", events=ev.T)  # the authors' README layout, another key
    assert_bit_equal(load_sequence(folder).events, seq.events)


def test_reading_float_files_of_other_tools(tmp_path, seq):
    folder = tmp_path / "seq"
    save_sequence(seq, folder, layout="paper")
    frames = np.load(folder / "frames.npz")["arr_0"]
    np.savez(folder / "frames.npz", frames.astype(np.float64))
    ev = np.load(folder / "fevents.npz")["arr_0"].astype(np.float64)
    ev[:, 3] = np.where(ev[:, 3] > 0, 1.0, 0.0)  # polarity 0/1: "positive if > 0"
    np.savez(folder / "fevents.npz", ev)
    got = load_sequence(folder)
    assert_bit_equal(got.events, seq.events)
    assert_bit_equal(got.rgb, seq.rgb)
    assert_bit_equal(got.depth, seq.depth)


def test_folder_with_only_the_papers_files(tmp_path, seq):
    folder = tmp_path / "seq"
    save_sequence(seq, folder, layout="paper")
    (folder / "poses_T_rgb_obj.npy").unlink()
    (folder / "rgbde.json").unlink()
    got = load_sequence(folder)
    np.testing.assert_allclose(got.T_rgb_obj, seq.T_rgb_obj, rtol=0, atol=1e-9)
    np.testing.assert_allclose(got.T_event_rgb, seq.T_event_rgb, rtol=0, atol=1e-12)
    assert got.meta == {}
    # Without the model name, (k1, k2, 0, 0, 0) reads back as the equivalent "k1k2" model.
    assert got.rgb_camera.distortion == "k1k2"
    np.testing.assert_array_equal(got.rgb_camera.opencv_distortion(), [0.1, -0.01, 0.0, 0.0])
    assert got.event_camera == seq.event_camera


@pytest.mark.parametrize(
    "dist, model",
    [([], "none"), ([0.0, 0.0, 0.0, 0.0], "none"), ([0.1, 0.2, 0.0, 0.0], "k1k2"), ([0.1, 0.2, 0.01, 0.0, 0.3], "5"),
     ([0.1, 0.2, 0.01, 0.0, 0.3, 0.0, 0.0, 0.4], "rational")],
)
def test_camera_json_distortion_lengths(tmp_path, dist, model):
    d = {"focalX": 1.0, "focalY": 2.0, "centerX": 3.0, "centerY": 4.0, "width": 10, "height": 8, "distortion": dist}
    cam = camera_from_paper(d, tmp_path / "camera.json")
    assert cam.distortion == model
    assert (cam.fx, cam.fy, cam.cx, cam.cy, cam.width, cam.height) == (1.0, 2.0, 3.0, 4.0, 10, 8)


# --------------------------------------------------------------------------- events and windows


def window_by_mask(events, t0, t1):
    t = events["t"]
    return events[(t >= t0) & (t < t1)]


def windows_to_try(events):
    t = events["t"]
    first, last = int(t[0]), int(t[-1])
    ms = lambda k: first + 1000 * k  # noqa: E731 - millisecond boundaries of the index (offset = first event)
    return [
        (first, last + 1),  # everything
        (first - 10_000, first),  # before the start: empty
        (first - 10_000, first + 1),  # ends just after the first event
        (last, last + 1),  # only the last timestamp
        (last + 1, last + 50_000),  # after the end: empty
        (1_060_000, 1_110_000),  # inside the gap: empty
        (1_040_000, 1_130_000),  # across the gap
        (ms(3), ms(4)),  # exactly one index millisecond
        (ms(3) + 1, ms(7) - 1),
        (int(t[10]), int(t[10]) + 1),  # the tied timestamps
        (int(t[10]) + 1, int(t[25])),
        (int(t[500]), int(t[500])),  # t1 == t0: empty
        (int(t[600]), int(t[500])),  # t1 < t0: empty
        (0, 10**12),
    ]


def test_events_between_is_half_open(seq):
    t = seq.events["t"]
    t0, t1 = int(t[100]), int(t[200])
    got = seq.events_between(t0, t1)
    assert_bit_equal(got, window_by_mask(seq.events, t0, t1))
    assert got["t"].min() == t0 and got["t"].max() < t1


def test_h5_windows_equal_in_memory_windows(tmp_path, seq):
    save_sequence(seq, tmp_path / "s.h5")
    memory = InMemoryEvents(seq.events)
    with load_sequence(tmp_path / "s.h5") as got:
        assert got.event_source.t_range == memory.t_range
        assert len(got.event_source) == len(memory) == N_EVENTS
        for t0, t1 in windows_to_try(seq.events):
            want = window_by_mask(seq.events, t0, t1)
            assert_bit_equal(memory.window(t0, t1), want)
            assert_bit_equal(got.events_between(t0, t1), want)


@pytest.mark.parametrize("chunk", [7, 100, 1 << 16])
def test_streaming_writer_builds_the_index(tmp_path, seq, monkeypatch, chunk):
    monkeypatch.setattr(h5_layout, "H5_EVENT_CHUNK", chunk)
    rng = np.random.default_rng(1)
    ev = seq.events
    cuts = np.sort(rng.choice(np.arange(1, ev.size), 40, replace=False))
    path = tmp_path / "stream.h5"
    with H5SequenceWriter(
        path, rgb_camera=seq.rgb_camera, event_camera=seq.event_camera, T_event_rgb=seq.T_event_rgb, meta=seq.meta
    ) as w:
        for i in range(N):  # frames interleaved with packets, as a simulator would
            w.add_frame(seq.rgb[i], seq.depth[i], seq.frame_t_us[i], seq.T_rgb_obj[i])
        for packet in np.split(ev, cuts):
            w.add_events(packet)
        w.add_events(ev[:0])  # an empty packet is fine
        for frame, t in zip(seq.aps, seq.aps_t_us):
            w.add_aps(frame, t)
    import h5py

    with h5py.File(path, "r") as f:
        idx = f["events/ms_to_idx"][...]
        offset = int(f["events/ms_to_idx"].attrs["t_offset_us"])
    t = ev["t"]
    assert offset == t[0]
    bounds = offset + 1000 * np.arange(idx.size)
    np.testing.assert_array_equal(idx, np.searchsorted(t, bounds, side="left"))
    assert idx[-1] == ev.size and bounds[-1] > t[-1] and bounds[-2] <= t[-1]
    got = load_sequence(path)
    assert_same_sequence(got, seq)
    for t0, t1 in windows_to_try(ev):
        assert_bit_equal(got.events_between(t0, t1), window_by_mask(ev, t0, t1))
    got.close()


def test_h5_with_no_events(tmp_path, seq):
    seq.events = seq.events[:0]
    save_sequence(seq, tmp_path / "s.h5")
    with load_sequence(tmp_path / "s.h5") as got:
        assert len(got.event_source) == 0
        assert got.event_source.t_range == (0, 0)
        assert got.events_between(0, 10**9).size == 0
        assert got.event_array().dtype == EVENT_DTYPE


def test_lazy_sources_pickle_for_workers(tmp_path, seq):
    save_sequence(seq, tmp_path / "s.h5")
    with load_sequence(tmp_path / "s.h5") as got:
        events = pickle.loads(pickle.dumps(got.events))
        rgb = pickle.loads(pickle.dumps(got.rgb))
        t0, t1 = 1_000_000, 1_030_000
        assert_bit_equal(events.window(t0, t1), window_by_mask(seq.events, t0, t1))
        assert_bit_equal(rgb[4], seq.rgb[4])
        events.close()


# --------------------------------------------------------------------------- stats


def test_stats_of_constant_velocity_trajectory():
    n, dt_us = 31, 33_333
    t_us = 5_000 + np.arange(n, dtype=np.int64) * dt_us
    t_s = (t_us - t_us[0]) / 1e6
    direction = np.array([1.0, 2.0, -2.0]) / 3.0
    axis = np.array([0.0, 0.6, 0.8])
    R0 = Rotation.from_rotvec([0.3, -0.2, 0.1]).as_matrix()
    T = np.zeros((n, 4, 4))
    T[:, 3, 3] = 1.0
    T[:, :3, 3] = np.array([0.0, 0.0, 0.7]) + 0.3 * t_s[:, None] * direction  # 0.3 m/s
    T[:, :3, :3] = Rotation.from_rotvec(np.deg2rad(90.0) * t_s[:, None] * axis).as_matrix() @ R0  # 90 deg/s
    seq = make_sequence(aps=False)
    seq = Sequence(
        rgb=np.zeros((n, H, W, 3), np.uint8),
        depth=np.zeros((n, H, W), np.float32),
        frame_t_us=t_us,
        events=seq.events,
        rgb_camera=seq.rgb_camera,
        event_camera=seq.event_camera,
        T_event_rgb=seq.T_event_rgb,
        T_rgb_obj=T,
    )
    seq.validate()
    stats = sequence_stats(seq)
    assert stats["num_frames"] == n
    assert stats["duration_s"] == pytest.approx((n - 1) * dt_us / 1e6)
    assert stats["frame_rate_hz"] == pytest.approx(1e6 / dt_us)
    assert stats["rgb_size"] == [W, H] and stats["event_size"] == list(SENSOR)
    assert stats["num_events"] == N_EVENTS
    span = (int(seq.events["t"][-1]) - int(seq.events["t"][0])) / 1e6
    assert stats["event_rate_per_s"] == pytest.approx(N_EVENTS / span)
    speed = stats["speed"]
    for key in ("median", "p90", "max"):
        assert speed["translation_m_per_s"][key] == pytest.approx(0.3, rel=1e-9)
        assert speed["rotation_deg_per_s"][key] == pytest.approx(90.0, rel=1e-9)
        assert speed["translation_mm_per_frame"][key] == pytest.approx(0.3 * dt_us / 1e3, rel=1e-9)
        assert speed["rotation_deg_per_frame"][key] == pytest.approx(90.0 * dt_us / 1e6, rel=1e-9)


def test_stats_without_poses(seq):
    seq.T_rgb_obj = None
    stats = sequence_stats(seq)
    assert stats["speed"] is None
    assert stats["num_aps_frames"] == 3
    json.dumps(stats)  # plain JSON for `rgbde inspect`


def test_sequence_accepts_an_event_source(tmp_path, seq):
    seq.events = InMemoryEvents(seq.events.copy())
    seq.validate()
    want = seq.event_array()
    save_sequence(seq, tmp_path / "s.h5")
    with load_sequence(tmp_path / "s.h5") as got:
        assert_bit_equal(got.event_array(), want)
