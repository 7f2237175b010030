"""Bad files and failed writes: a clear InputError naming the file, and nothing lost."""

from __future__ import annotations

import json
import os

import h5py
import numpy as np
import pytest

from rgbde.errors import InputError
from rgbde.events import make_events
from rgbde.geometry import CameraModel, pose_from_rotvec_translation
from rgbde.io import H5SequenceWriter, Sequence, atomic_dir, atomic_write_path, load_sequence, save_sequence
from rgbde.io import paper_layout

N, H, W = 4, 12, 16


def make_sequence(seed: int = 0) -> Sequence:
    rng = np.random.default_rng(seed)
    n_ev = 300
    return Sequence(
        rgb=rng.integers(0, 256, (N, H, W, 3), dtype=np.uint8),
        depth=(rng.integers(0, 2000, (N, H, W)) / 1000).astype(np.float32),
        frame_t_us=np.arange(N, dtype=np.int64) * 33_333,
        events=make_events(
            rng.integers(0, 40, n_ev), rng.integers(0, 30, n_ev), np.sort(rng.integers(0, 100_000, n_ev)),
            rng.choice([-1, 1], n_ev),
        ),
        rgb_camera=CameraModel(W, H, 20.0, 20.0, 7.5, 5.5),
        event_camera=CameraModel(40, 30, 30.0, 30.0, 19.5, 14.5),
        T_event_rgb=pose_from_rotvec_translation(np.array([0.0, 0.01, 0.0]), np.array([0.05, 0.0, 0.0])),
        T_rgb_obj=pose_from_rotvec_translation(rng.normal(0, 1, (N, 3)), rng.normal(0, 0.1, (N, 3)) + [0, 0, 0.5]),
        meta={"object": "duck"},
    )


@pytest.fixture
def folder(tmp_path):
    path = tmp_path / "seq"
    save_sequence(make_sequence(), path, layout="paper")
    return path


def raises_naming(path, *words):
    """Context: an InputError whose ``where`` is ``path`` and whose message has ``words``."""

    class _Check:
        def __enter__(self):
            self._ctx = pytest.raises(InputError)
            self.info = self._ctx.__enter__()
            return self.info

        def __exit__(self, *exc):
            handled = self._ctx.__exit__(*exc)
            err = self.info.value
            assert err.where == str(path), f"error names {err.where!r}, expected {str(path)!r}"
            assert str(path) in str(err)
            for w in words:
                assert w in err.problem, f"{w!r} not in {err.problem!r}"
            return handled

    return _Check()


def leftovers(directory):
    """Temporary siblings our atomic writers would leave behind."""
    return [p.name for p in directory.iterdir() if ".tmp-" in p.name or ".old-" in p.name]


def snapshot(path):
    if path.is_file():
        return path.read_bytes()
    return {p.relative_to(path).as_posix(): p.read_bytes() for p in sorted(path.rglob("*")) if p.is_file()}


# --------------------------------------------------------------------------- paper layout files


def test_folder_without_frames(folder):
    (folder / "frames.npz").unlink()
    with raises_naming(folder / "frames.npz", "missing"):
        load_sequence(folder)


@pytest.mark.parametrize("name", ["ts_frames.npz", "fevents.npz", "camera.json", "dvs.json", "transfo_mat.npy"])
def test_missing_required_file(folder, name):
    (folder / name).unlink()
    with raises_naming(folder / name, "missing"):
        load_sequence(folder)


def test_missing_path():
    with pytest.raises(InputError, match="does not exist"):
        load_sequence("/nonexistent/rgbde/seq.h5")


def test_frames_with_three_channels(folder):
    frames = np.load(folder / "frames.npz")["arr_0"]
    np.savez_compressed(folder / "frames.npz", frames[..., :3])
    with raises_naming(folder / "frames.npz", "(N, H, W, 4)", "(4, 12, 16, 3)"):
        load_sequence(folder)


def test_frames_of_wrong_size_for_camera(folder):
    frames = np.load(folder / "frames.npz")["arr_0"]
    np.savez_compressed(folder / "frames.npz", frames[:, :10])
    with raises_naming(folder / "frames.npz", "camera.json"):
        load_sequence(folder)


def test_frames_npz_with_two_arrays(folder):
    frames = np.load(folder / "frames.npz")["arr_0"]
    np.savez(folder / "frames.npz", frames, frames)
    with raises_naming(folder / "frames.npz", "exactly one array"):
        load_sequence(folder)


def test_corrupt_npz(folder):
    (folder / "frames.npz").write_bytes(b"not a zip file")
    with raises_naming(folder / "frames.npz", "cannot be read"):
        load_sequence(folder)


def test_poses_with_five_columns(folder):
    np.save(folder / "poses.npy", np.zeros((N, 5)))
    with raises_naming(folder / "poses.npy", "(N, 6)", "(4, 5)"):
        load_sequence(folder)


def test_pose_count_differs_from_frames(folder):
    np.save(folder / "poses.npy", np.load(folder / "poses.npy")[:-1])
    with raises_naming(folder / "poses.npy", "3 poses", "4 frames"):
        load_sequence(folder)


def test_nan_pose(folder):
    poses = np.load(folder / "poses.npy")
    poses[2, 4] = np.nan
    np.save(folder / "poses.npy", poses)
    with raises_naming(folder / "poses.npy", "pose 2", "NaN"):
        load_sequence(folder)


def test_nan_in_exact_pose_copy(folder):
    T = np.load(folder / "poses_T_rgb_obj.npy")
    T[1, 0, 3] = np.nan
    np.save(folder / "poses_T_rgb_obj.npy", T)
    with raises_naming(folder / "poses_T_rgb_obj.npy", "NaN"):
        load_sequence(folder)


def test_exact_pose_copy_that_disagrees(folder):
    T = np.load(folder / "poses_T_rgb_obj.npy")
    T[1, 0, 3] += 0.01  # someone edited one of the two files
    np.save(folder / "poses_T_rgb_obj.npy", T)
    with raises_naming(folder / "poses_T_rgb_obj.npy", "disagrees with poses.npy"):
        load_sequence(folder)


def test_non_monotonic_frame_timestamps(folder):
    np.savez_compressed(folder / "ts_frames.npz", np.array([0, 33_333, 33_000, 99_999]))
    with raises_naming(folder / "ts_frames.npz", "strictly increasing", "entry 2"):
        load_sequence(folder)


def test_timestamp_count_differs_from_frames(folder):
    np.savez_compressed(folder / "ts_frames.npz", np.arange(N + 1) * 10)
    with raises_naming(folder / "ts_frames.npz", "5 timestamps", "4 frames"):
        load_sequence(folder)


@pytest.mark.parametrize("length", [1, 3, 6, 12])
def test_unknown_distortion_length(folder, length):
    cam = json.loads((folder / "camera.json").read_text())
    cam["distortion"] = [0.0] * length
    (folder / "camera.json").write_text(json.dumps(cam))
    with raises_naming(folder / "camera.json", "distortion", f"{length} coefficients"):
        load_sequence(folder)


def test_camera_json_missing_key(folder):
    cam = json.loads((folder / "dvs.json").read_text())
    del cam["focalY"]
    (folder / "dvs.json").write_text(json.dumps(cam))
    with raises_naming(folder / "dvs.json", "focalY"):
        load_sequence(folder)


def test_camera_json_not_json(folder):
    (folder / "camera.json").write_text("{focalX: 1")
    with raises_naming(folder / "camera.json", "JSON"):
        load_sequence(folder)


def test_unsorted_event_timestamps(folder):
    ev = np.load(folder / "fevents.npz")["arr_0"]
    ev[[10, 11], 0] = ev[[11, 10], 0] + [0, 5]  # swap and make sure they differ
    ev[10, 0] = ev[11, 0] + 1
    np.savez_compressed(folder / "fevents.npz", ev)
    with raises_naming(folder / "fevents.npz", "not sorted", "event 11"):
        load_sequence(folder)


def test_events_outside_the_sensor(folder):
    ev = np.load(folder / "fevents.npz")["arr_0"]
    ev[5, 1] = 40  # dvs.json says width 40
    np.savez_compressed(folder / "fevents.npz", ev)
    with raises_naming(folder / "fevents.npz", "x = 40", "width 40"):
        load_sequence(folder)


def test_events_with_wrong_shape(folder):
    np.savez_compressed(folder / "fevents.npz", np.zeros((10, 5)))
    with raises_naming(folder / "fevents.npz", "(N, 4) or (4, N)"):
        load_sequence(folder)


def test_negative_event_coordinates(folder):
    ev = np.load(folder / "fevents.npz")["arr_0"]
    ev[3, 2] = -1
    np.savez_compressed(folder / "fevents.npz", ev)
    with raises_naming(folder / "fevents.npz", "event y", ">= 0"):
        load_sequence(folder)


def test_extrinsics_with_wrong_shape(folder):
    np.save(folder / "transfo_mat.npy", np.eye(3))
    with raises_naming(folder / "transfo_mat.npy", "(4, 4)"):
        load_sequence(folder)


def test_aps_frames_without_timestamps(folder):
    np.savez_compressed(folder / "davis_frame.npz", np.zeros((2, 30, 40), np.uint8))
    with raises_naming(folder / "davis_frame_ts.npz", "missing", "davis_frame.npz"):
        load_sequence(folder)


# --------------------------------------------------------------------------- HDF5 files


def test_h5_file_that_is_not_ours(tmp_path):
    path = tmp_path / "other.h5"
    with h5py.File(path, "w") as f:
        f["x"] = np.zeros(3)
    with raises_naming(path, "not an rgbde sequence"):
        load_sequence(path)


def test_h5_suffix_but_not_hdf5(tmp_path):
    path = tmp_path / "broken.h5"
    path.write_bytes(b"garbage")
    with raises_naming(path, "cannot be opened as HDF5"):
        load_sequence(path)


def test_h5_from_a_newer_rgbde(tmp_path):
    path = tmp_path / "s.h5"
    save_sequence(make_sequence(), path)
    with h5py.File(path, "a") as f:
        f.attrs["format_version"] = 99
    with raises_naming(path, "format_version 99"):
        load_sequence(path)


def test_h5_missing_dataset(tmp_path):
    path = tmp_path / "s.h5"
    save_sequence(make_sequence(), path)
    with h5py.File(path, "a") as f:
        del f["frames/depth"]
    with raises_naming(path, "/frames/depth"):
        load_sequence(path)


def test_h5_unsorted_events_are_found(tmp_path):
    path = tmp_path / "s.h5"
    save_sequence(make_sequence(), path)
    with h5py.File(path, "a") as f:
        t = f["events/t"][...]
        t[50] = t[51] + 1
        f["events/t"][...] = t
    with raises_naming(path, "not sorted"):
        load_sequence(path)


# --------------------------------------------------------------------------- invalid sequences


def _broken(change):
    seq = make_sequence()
    change(seq)
    return seq


@pytest.mark.parametrize(
    "change, words",
    [
        (lambda s: s.events.__setitem__("t", s.events["t"][::-1].copy()), ["not sorted"]),
        (lambda s: s.events.__setitem__("p", np.zeros_like(s.events["p"])), ["polarity 0"]),
        (lambda s: s.events.__setitem__("y", np.full_like(s.events["y"], 30)), ["height 30"]),
        (lambda s: s.depth.__setitem__((1, 2, 3), np.nan), ["depth", "NaN"]),
        (lambda s: setattr(s, "depth", s.depth.astype(np.float64)), ["float32"]),
        (lambda s: setattr(s, "rgb", s.rgb[:, :, :, :2]), ["rgb", "(4, 12, 16, 3)"]),
        (lambda s: setattr(s, "T_rgb_obj", s.T_rgb_obj[:3]), ["T_rgb_obj", "(4, 4, 4)"]),
        (lambda s: s.T_rgb_obj.__setitem__((0, 0, 0), np.nan), ["NaN"]),
        (lambda s: setattr(s, "frame_t_us", s.frame_t_us[::-1].copy()), ["strictly increasing"]),
        (lambda s: setattr(s, "frame_t_us", s.frame_t_us.astype(np.float64)), ["integer microseconds"]),
        (lambda s: setattr(s, "aps", np.zeros((2, 30, 40), np.uint8)), ["aps and aps_t_us"]),
        (lambda s: setattr(s, "T_event_rgb", np.eye(3)), ["T_event_rgb"]),
    ],
)
def test_validate_rejects(change, words):
    with raises_naming("my_seq", *words):
        _broken(change).validate("my_seq")


# --------------------------------------------------------------------------- failed writes


@pytest.mark.parametrize("name", ["s.h5", "folder"])
def test_invalid_sequence_writes_nothing(tmp_path, name):
    seq = _broken(lambda s: s.depth.__setitem__((0, 0, 0), -1.0))
    with pytest.raises(InputError, match="negative"):
        save_sequence(seq, tmp_path / name)
    assert not (tmp_path / name).exists()
    assert leftovers(tmp_path) == []


@pytest.mark.parametrize("name", ["s.h5", "folder"])
def test_invalid_sequence_keeps_the_existing_output(tmp_path, name):
    save_sequence(make_sequence(seed=1), tmp_path / name)
    before = snapshot(tmp_path / name)
    seq = _broken(lambda s: s.T_rgb_obj.__setitem__((0, 1, 1), np.inf))
    with pytest.raises(InputError):
        save_sequence(seq, tmp_path / name, overwrite=True)
    assert snapshot(tmp_path / name) == before
    assert leftovers(tmp_path) == []


@pytest.mark.parametrize("name", ["s.h5", "folder"])
def test_existing_output_is_refused_without_overwrite(tmp_path, name):
    save_sequence(make_sequence(seed=1), tmp_path / name)
    before = snapshot(tmp_path / name)
    with raises_naming(tmp_path / name, "overwrite=True"):
        save_sequence(make_sequence(seed=2), tmp_path / name)
    assert snapshot(tmp_path / name) == before


@pytest.mark.parametrize("name", ["s.h5", "folder"])
def test_overwrite_replaces_the_output(tmp_path, name):
    save_sequence(make_sequence(seed=1), tmp_path / name)
    save_sequence(make_sequence(seed=2), tmp_path / name, overwrite=True)
    got = load_sequence(tmp_path / name, lazy=False)
    np.testing.assert_array_equal(got.rgb, make_sequence(seed=2).rgb)
    assert leftovers(tmp_path) == []


def test_crash_while_writing_paper_folder(tmp_path, monkeypatch):
    path = tmp_path / "folder"
    save_sequence(make_sequence(seed=1), path)
    before = snapshot(path)
    real = np.savez_compressed

    def failing(file, *args, **kwargs):
        if str(file).endswith("frames.npz"):
            raise OSError("disk full (injected)")
        return real(file, *args, **kwargs)

    monkeypatch.setattr(paper_layout.np, "savez_compressed", failing)
    with pytest.raises(OSError, match="injected"):
        save_sequence(make_sequence(seed=2), path, overwrite=True)
    assert snapshot(path) == before
    assert leftovers(tmp_path) == []


def test_crash_while_writing_h5(tmp_path, monkeypatch):
    path = tmp_path / "s.h5"
    save_sequence(make_sequence(seed=1), path)
    before = snapshot(path)

    def failing(self, events):
        raise RuntimeError("simulator crashed (injected)")

    monkeypatch.setattr(H5SequenceWriter, "add_events", failing)
    with pytest.raises(RuntimeError, match="injected"):
        save_sequence(make_sequence(seed=2), path, overwrite=True)
    assert snapshot(path) == before
    assert leftovers(tmp_path) == []


def _writer(path, seq, **kwargs):
    cams = {"rgb_camera": seq.rgb_camera, "event_camera": seq.event_camera}
    return H5SequenceWriter(path, **cams, T_event_rgb=seq.T_event_rgb, **kwargs)


def test_writer_rejects_bad_items_and_stays_usable(tmp_path):
    seq = make_sequence()
    path = tmp_path / "s.h5"
    with _writer(path, seq) as w:
        w.add_frame(seq.rgb[0], seq.depth[0], 100, seq.T_rgb_obj[0])
        with pytest.raises(InputError, match="must increase"):
            w.add_frame(seq.rgb[1], seq.depth[1], 100, seq.T_rgb_obj[1])
        with pytest.raises(InputError, match="every frame or for none"):
            w.add_frame(seq.rgb[1], seq.depth[1], 200)
        with pytest.raises(InputError, match="float32"):
            w.add_frame(seq.rgb[1], seq.depth[1].astype(np.float64), 200, seq.T_rgb_obj[1])
        w.add_frame(seq.rgb[1], seq.depth[1], 200, seq.T_rgb_obj[1])
        w.add_events(seq.events[100:])
        with pytest.raises(InputError, match="before the previous packet"):
            w.add_events(seq.events[:100])
    got = load_sequence(path)
    assert got.num_frames == 2 and got.num_events == seq.events.size - 100
    got.close()


def test_writer_exception_in_with_leaves_nothing(tmp_path):
    seq = make_sequence()
    path = tmp_path / "s.h5"
    with pytest.raises(KeyboardInterrupt):
        with _writer(path, seq) as w:
            w.add_frame(seq.rgb[0], seq.depth[0], 0)
            raise KeyboardInterrupt
    assert not path.exists() and leftovers(tmp_path) == []


def test_writer_without_frames_commits_nothing(tmp_path):
    seq = make_sequence()
    path = tmp_path / "s.h5"
    w = _writer(path, seq)
    w.add_events(seq.events)
    with raises_naming(path, "no frames"):
        w.close()
    assert not path.exists() and leftovers(tmp_path) == []


def test_writer_rejects_bad_meta(tmp_path):
    seq = make_sequence()
    with raises_naming("meta", "JSON"):
        _writer(tmp_path / "s.h5", seq, meta={"x": np.zeros(2)})
    assert leftovers(tmp_path) == []


# --------------------------------------------------------------------------- atomic helpers


def test_atomic_write_path(tmp_path):
    path = tmp_path / "out.bin"
    path.write_bytes(b"old")
    with pytest.raises(ValueError):
        with atomic_write_path(path) as tmp:
            assert tmp.name == f".out.bin.tmp-{os.getpid()}" and tmp.parent == tmp_path
            tmp.write_bytes(b"half")
            raise ValueError("boom")
    assert path.read_bytes() == b"old" and leftovers(tmp_path) == []
    with atomic_write_path(path) as tmp:
        tmp.write_bytes(b"new")
    assert path.read_bytes() == b"new" and leftovers(tmp_path) == []


def test_atomic_dir(tmp_path):
    path = tmp_path / "d"
    with atomic_dir(path) as tmp:
        assert tmp.name == f".d.tmp-{os.getpid()}"
        (tmp / "a").write_text("1")
    assert (path / "a").read_text() == "1"
    with raises_naming(path, "overwrite=True"):
        with atomic_dir(path):
            pass
    with pytest.raises(ValueError):
        with atomic_dir(path, overwrite=True) as tmp:
            (tmp / "b").write_text("2")
            raise ValueError("boom")
    assert sorted(p.name for p in path.iterdir()) == ["a"]
    with atomic_dir(path, overwrite=True) as tmp:
        (tmp / "b").write_text("2")
    assert sorted(p.name for p in path.iterdir()) == ["b"]
    assert leftovers(tmp_path) == []


def test_atomic_write_refuses_a_folder_and_a_file_in_the_way(tmp_path):
    """A folder where the file should go, or a file where a parent folder should be: named, nothing written."""
    folder = tmp_path / "taken"
    folder.mkdir()
    ran = []
    with raises_naming(folder, "is a folder"):
        with atomic_write_path(folder) as tmp:
            ran.append(tmp)  # refused before the body runs: no work is wasted
    assert ran == [] and list(folder.iterdir()) == []
    blocker = tmp_path / "notes.txt"
    blocker.write_text("mine")
    with raises_naming(blocker / "sub" / "out.npy", "notes.txt exists and is not a folder"):
        with atomic_write_path(blocker / "sub" / "out.npy"):
            pass
    assert blocker.read_text() == "mine"
    assert leftovers(tmp_path) == []


def test_png_and_video_writers_refuse_bad_paths_and_leave_nothing(tmp_path):
    from rgbde.viz.images import write_png
    from rgbde.viz.video import overlay_video

    (tmp_path / "shot.png").mkdir()
    with raises_naming(tmp_path / "shot.png", "is a folder"):
        write_png(tmp_path / "shot.png", np.zeros((4, 4, 3), np.uint8))
    write_png(tmp_path / "ok.png", np.full((4, 4), 7, np.uint8))
    assert (tmp_path / "ok.png").stat().st_size > 0
    with raises_naming(tmp_path / "clip.avi", "must end in .mp4"):
        overlay_video(make_sequence(), {"frame": None}, tmp_path / "clip.avi", mesh=None, renderer=object())
    assert leftovers(tmp_path) == []


def _corrupt(path, offset: int, size: int) -> None:
    with open(path, "r+b") as f:
        f.seek(offset)
        f.write(bytes(np.random.default_rng(0).integers(0, 256, size, dtype=np.uint8)))


def test_damaged_hdf5_chunks_and_headers_name_the_file(tmp_path):
    """Corruption inside a file that still opens: the first read of the damage names the file, no h5py trace."""
    path = tmp_path / "seq.h5"
    save_sequence(make_sequence(), path)
    with h5py.File(path, "r") as f:
        chunk = f["frames/rgb"].id.get_chunk_info(1)
        header = h5py.h5o.get_info(f["poses"].id).addr
    chunk_hit = tmp_path / "chunk.h5"
    chunk_hit.write_bytes(path.read_bytes())
    _corrupt(chunk_hit, chunk.byte_offset, chunk.size)
    with load_sequence(chunk_hit) as seq:
        seq.frame(0)  # an undamaged chunk still reads
        with raises_naming(chunk_hit, "is damaged", "/frames/rgb"):
            seq.frame(1)
    header_hit = tmp_path / "header.h5"
    header_hit.write_bytes(path.read_bytes())
    _corrupt(header_hit, header, 64)
    with raises_naming(header_hit, "is damaged"):
        load_sequence(header_hit)


def test_a_trajectory_without_its_arrays_is_named_once(tmp_path):
    """The missing-keys error is not re-wrapped as an unreadable file (InputError is a ValueError)."""
    from rgbde.synth.trajectory import load_trajectory

    path = tmp_path / "traj.npz"
    np.savez(path, times=np.array([0, 1]))
    with pytest.raises(InputError) as info:
        load_trajectory(path)
    assert str(info.value) == f"{path}: needs arrays 't_us' and 'T_rgb_obj', found ['times']"


def test_numpy_read_errors_give_a_message_even_when_numpy_gives_none():
    from rgbde.errors import exception_text

    assert exception_text(EOFError()) == "EOFError"
    assert exception_text(EOFError("No data left in file")) == "No data left in file"
