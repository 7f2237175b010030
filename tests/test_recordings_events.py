"""Event files: AEDAT 4 (written by dv-processing), DSEC-style HDF5, RPG text, the paper's npz."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

from rgbde.errors import InputError
from rgbde.events import EVENT_DTYPE, make_events
from rgbde.io.paper_layout import events_to_paper
from rgbde.recordings import (
    H5EventWriter,
    H5Events,
    TextEvents,
    inspect_recording,
    open_events,
    read_events,
    write_events,
)
from rgbde.recordings import event_stream, rpg_text

SENSOR = (346, 260)


def random_events(n: int = 20_000, seed: int = 0, t0: int = 1_000_000, span_us: int = 400_000) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = np.sort(rng.integers(t0, t0 + span_us, n))
    if n > 110:
        t[100:110] = t[100]  # equal timestamps happen
    return make_events(rng.integers(0, SENSOR[0], n), rng.integers(0, SENSOR[1], n), t, rng.choice([-1, 1], n))


@pytest.fixture(scope="module")
def events():
    return random_events()


def windows(events, rng, k=12):
    lo, hi = int(events["t"][0]), int(events["t"][-1])
    out = [(lo, hi + 1), (lo - 500, lo + 1), (hi, hi + 1), (hi + 1, hi + 50), (lo + 10, lo + 10), (lo + 7, lo + 3)]
    out += [tuple(sorted(rng.integers(lo - 1000, hi + 1000, 2))) for _ in range(k)]
    out += [(int(events["t"][i]), int(events["t"][i]) + 1000) for i in (0, 105, 5_000)]  # on an event's time
    return out


def check_windows(src, events, seed=1):
    """Each window returns exactly the events with t0 <= t < t1, in order."""
    rng = np.random.default_rng(seed)
    for t0, t1 in windows(events, rng):
        expected = events[(events["t"] >= t0) & (events["t"] < t1)]
        got = src.window(t0, t1)
        assert got.dtype == EVENT_DTYPE
        np.testing.assert_array_equal(got, expected, err_msg=f"window [{t0}, {t1})")
    for i0, i1 in ((0, 1), (0, len(events)), (123, 4567), (len(events) - 5, len(events) + 10), (50, 10)):
        np.testing.assert_array_equal(src.slice(i0, i1), events[max(i0, 0):max(i1, i0)][: max(0, i1 - i0)])
    assert len(src) == len(events)
    assert src.t_range == (int(events["t"][0]), int(events["t"][-1]) + 1)


# --------------------------------------------------------------------------- AEDAT 4


def write_aedat4_with_dv(path, events, *, packet=3_000, triggers=None, frames=None, resolution=SENSOR):
    """An independent writer: iniVation's dv-processing (``MonoCameraWriter``)."""
    dv = pytest.importorskip("dv_processing")
    cfg = dv.io.MonoCameraWriter.EventOnlyConfig("DAVIS346_test", resolution)
    if triggers is not None:
        cfg.addTriggerStream()
    if frames is not None:
        cfg.addFrameStream(resolution)
    writer = dv.io.MonoCameraWriter(str(path), cfg)
    for i0 in range(0, len(events), packet):
        store = dv.EventStore()
        for x, y, t, p in events[i0:i0 + packet].tolist():
            store.push_back(int(t), int(x), int(y), bool(p > 0))
        writer.writeEvents(store)
    for t in triggers if triggers is not None else ():
        writer.writeTrigger(dv.Trigger(int(t), dv.TriggerType.EXTERNAL_SIGNAL_RISING_EDGE))
    for t, img in frames if frames is not None else ():
        writer.writeFrame(dv.Frame(int(t), img))
    del writer  # closes the file
    return path


@pytest.fixture(scope="module")
def aedat4_file(tmp_path_factory, events):
    path = tmp_path_factory.mktemp("aedat") / "rec.aedat4"
    rng = np.random.default_rng(3)
    frames = [(1_000_000 + k * 100_000, rng.integers(0, 256, (SENSOR[1], SENSOR[0]), dtype=np.uint8))
              for k in range(3)]
    return write_aedat4_with_dv(path, events, triggers=1_000_000 + 33_333 * np.arange(12), frames=frames), frames


def test_aedat4_round_trip_event_for_event(aedat4_file, events):
    pytest.importorskip("aedat")
    from rgbde.recordings import Aedat4Events, read_aedat4_events

    path, _ = aedat4_file
    np.testing.assert_array_equal(read_aedat4_events(path), events)
    src = Aedat4Events(path)
    assert src.sensor_size == SENSOR and src.num_packets == -(-len(events) // 3_000)
    check_windows(src, events)


def test_aedat4_triggers_frames_and_summary(aedat4_file, events):
    pytest.importorskip("aedat")
    from rgbde.recordings import iter_aedat4_frames, read_aedat4_triggers

    path, frames = aedat4_file
    trig = read_aedat4_triggers(path)
    np.testing.assert_array_equal(trig["t"], 1_000_000 + 33_333 * np.arange(12))
    assert set(trig["source"]) == {1}  # external rising edge
    got = list(iter_aedat4_frames(path))
    assert [t for t, _ in got] == [t for t, _ in frames]
    for (_, a), (_, b) in zip(got, frames):
        np.testing.assert_array_equal(a, b)
    info = inspect_recording(path)
    json.dumps(info)
    ev = next(s for s in info["streams"].values() if s["type"] == "events")
    assert ev["count"] == len(events) and ev["size"] == list(SENSOR)
    assert ev["t_first_us"] == int(events["t"][0]) and ev["t_last_us"] == int(events["t"][-1])


def test_aedat4_bad_files(tmp_path, events):
    pytest.importorskip("aedat")
    from rgbde.recordings import Aedat4Events

    path = write_aedat4_with_dv(tmp_path / "ok.aedat4", events[:5_000])
    data = path.read_bytes()
    cut = tmp_path / "cut.aedat4"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError, match="truncated or corrupt") as exc:
        len(Aedat4Events(cut))
    assert exc.value.where == str(cut)
    old = tmp_path / "old.aedat4"
    old.write_bytes(b"#!AER-DAT2.0\r\n" + b"\0" * 100)
    with pytest.raises(InputError, match="AEDAT 2.0"):
        Aedat4Events(old)
    wide = write_aedat4_with_dv(tmp_path / "small_sensor.aedat4", events[:100], resolution=(200, 260))
    with pytest.raises(InputError, match="outside the sensor") as exc:
        len(Aedat4Events(wide))
    assert exc.value.where == str(wide)
    with pytest.raises(InputError, match="sensor is 200x260"):
        open_events(wide, sensor_size=SENSOR)


# --------------------------------------------------------------------------- HDF5


def test_h5_round_trip_and_windows(tmp_path, events):
    path = write_events(events, tmp_path / "ev.h5", sensor_size=SENSOR)
    src = open_events(path)
    assert isinstance(src, H5Events) and src.sensor_size == SENSOR
    np.testing.assert_array_equal(read_events(path), events)
    check_windows(src, events)
    with h5py.File(path, "r") as f:  # DSEC's layout
        assert f["events/p"].dtype == np.uint8 and set(np.unique(f["events/p"][...])) == {0, 1}
        t_offset = int(f["t_offset"][()])
        idx = f["ms_to_idx"][...]
        t = f["events/t"][...] + t_offset
        for m in (0, 1, 17, len(idx) - 2):
            assert idx[m] == np.searchsorted(t, t_offset + 1000 * m, side="left")
        assert idx[-1] == len(events)


def test_h5_reads_dsec_files_as_dsec_writes_them(tmp_path, events):
    """uint32 t relative to /t_offset, ms_to_idx at the root, p in {0, 1}, no sensor size."""
    path = tmp_path / "dsec.h5"
    t_offset = int(events["t"][0]) - 2_345
    t_rel = (events["t"] - t_offset).astype(np.uint32)
    with h5py.File(path, "w") as f:
        f["events/x"], f["events/y"] = events["x"], events["y"]
        f["events/t"], f["events/p"] = t_rel, (events["p"] > 0).astype(np.uint8)
        f["t_offset"] = np.int64(t_offset)
        f["ms_to_idx"] = np.searchsorted(t_rel, 1000 * np.arange(int(t_rel[-1]) // 1000 + 1), side="left").astype(
            np.uint64)
    src = H5Events(path, sensor_size=SENSOR)
    check_windows(src, events)
    no_index = tmp_path / "plain.h5"
    with h5py.File(no_index, "w") as f:
        for k in "xytp":
            f[f"events/{k}"] = events[k]
    check_windows(H5Events(no_index), events)
    info = inspect_recording(path)
    assert info["format"] == "dsec-h5" and info["num_events"] == len(events)


def test_h5_streamed_writer_matches_one_shot(tmp_path, events):
    path = tmp_path / "stream.h5"
    with H5EventWriter(path, width=SENSOR[0], height=SENSOR[1]) as w:
        for i0 in range(0, len(events), 777):
            w.add(events[i0:i0 + 777])
    np.testing.assert_array_equal(read_events(path), events)


def test_h5_bad_events_named_and_nothing_written(tmp_path, events):
    bad = events[:1000].copy()
    bad["x"][500] = SENSOR[0]
    out = tmp_path / "bad.h5"
    with pytest.raises(InputError, match="event 500 has x = 346, outside the sensor") as exc:
        write_events(bad, out, sensor_size=SENSOR)
    assert exc.value.where == str(out)
    assert list(tmp_path.iterdir()) == []  # no file, no temporary
    unsorted = events[:1000].copy()
    unsorted["t"][600] = unsorted["t"][0] - 1
    with pytest.raises(InputError, match="not sorted: event 600"):
        write_events(unsorted, out, sensor_size=SENSOR)
    assert list(tmp_path.iterdir()) == []
    # a file that holds them is refused on reading, naming it and the event
    path = tmp_path / "holds_bad.h5"
    with h5py.File(path, "w") as f:
        for k in "xytp":
            f[f"events/{k}"] = unsorted[k] if k != "p" else (unsorted["p"] > 0).astype(np.uint8)
    with pytest.raises(InputError, match="not sorted: event 600") as exc:
        H5Events(path)
    assert exc.value.where == str(path)
    with h5py.File(path, "a") as f:
        f["events/t"][...] = np.sort(f["events/t"][...])
        f["events/x"][10] = 999
    with pytest.raises(InputError, match="event 10 has x = 999"):
        H5Events(path, sensor_size=SENSOR)


# --------------------------------------------------------------------------- RPG text


def test_text_round_trip_windows_and_chunks(tmp_path, events, monkeypatch):
    monkeypatch.setattr(rpg_text, "CHUNK_LINES", 1_000)  # many chunks: windows seek between them
    path = write_events(events, tmp_path / "events.txt", sensor_size=SENSOR)
    lines = path.read_text().splitlines()
    assert lines[0] == "346 260"
    t, x, y, p = lines[1].split()
    assert t == f"{events['t'][0] // 1_000_000}.{events['t'][0] % 1_000_000:06d}" and p in ("0", "1")
    src = TextEvents(path)
    assert src.sensor_size == SENSOR and src.num_packets == 20
    np.testing.assert_array_equal(read_events(path), events)
    check_windows(src, events)


def test_text_reads_rpg_files(tmp_path):
    path = tmp_path / "rpg.txt"
    path.write_text("# RPG event camera dataset style\n0.003811000 96 133 0\n0.003820001 127 171 1\n\n"
                    "1.000000 0 0 1\n")
    ev = read_events(path)
    assert ev["t"].tolist() == [3811, 3820, 1_000_000]
    assert ev["x"].tolist() == [96, 127, 0] and ev["p"].tolist() == [-1, 1, 1]
    assert rpg_text.format_seconds(np.array([-1, 0, 1_234_567])) == ["-0.000001", "0.000000", "1.234567"]


@pytest.mark.parametrize("line,problem", [
    ("0.5 10 20", "expected 't x y p'"),
    ("0.5 10 abc 1", "expected 't x y p'"),
    ("0.5 10.5 20 1", "x must be a whole number"),
    ("0.5 10 20 2", "polarity must be 1"),
    ("nan 10 20 1", "timestamp is not a finite number"),
])
def test_text_bad_line_names_the_line(tmp_path, line, problem):
    path = tmp_path / "bad.txt"
    path.write_text("0.1 1 2 1\n0.2 3 4 0\n# comment\n" + line + "\n0.9 1 1 1\n")
    with pytest.raises(InputError) as exc:
        read_events(path)
    assert exc.value.where == str(path)
    assert f"line 4: {problem}" in exc.value.problem and line in exc.value.problem


def test_text_unsorted_and_outside_the_sensor_name_the_line(tmp_path):
    path = tmp_path / "u.txt"
    path.write_text("0.1 1 2 1\n0.3 3 4 0\n0.2 5 6 1\n")
    with pytest.raises(InputError, match="not sorted: line 3 has t = 200000 us < 300000 us"):
        read_events(path)
    path.write_text("10 10\n0.1 1 2 1\n0.3 3 12 0\n")
    with pytest.raises(InputError, match="line 3 has y = 12, outside the sensor"):
        read_events(path)


def test_text_write_refuses_to_overwrite_and_leaves_no_partial_file(tmp_path, events):
    path = write_events(events[:10], tmp_path / "a.txt")
    before = path.read_bytes()
    with pytest.raises(InputError, match="already exists"):
        write_events(events, path)

    def broken():
        yield events[:5]
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError):
        write_events(broken(), path, overwrite=True)
    assert path.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == ["a.txt"]


# --------------------------------------------------------------------------- the paper's npz


def test_npz_round_trip_and_layouts(tmp_path, events):
    path = write_events(events, tmp_path / "fevents.npz")
    with np.load(path) as f:
        raw = f["arr_0"]
    np.testing.assert_array_equal(raw, events_to_paper(events))  # (N, 4) [t_us, x, y, p]
    np.testing.assert_array_equal(read_events(path), events)
    check_windows(open_events(path), events)
    np.savez(tmp_path / "t.npz", events_to_paper(events).T)  # the README's 4 x N
    np.testing.assert_array_equal(read_events(tmp_path / "t.npz"), events)
    bad = events_to_paper(events[:100])
    bad[40, 1] = 500
    np.savez(tmp_path / "bad.npz", bad)
    with pytest.raises(InputError, match="event 40 has x = 500, outside the sensor"):
        read_events(tmp_path / "bad.npz", sensor_size=SENSOR)


# --------------------------------------------------------------------------- bounded memory


def test_window_reads_only_the_packets_it_needs(tmp_path, events, monkeypatch):
    monkeypatch.setattr(rpg_text, "CHUNK_LINES", 500)
    src = TextEvents(write_events(events, tmp_path / "e.txt"))
    src.scan()
    decoded = []
    real = rpg_text.parse_chunk

    def counting(chunk, path):
        out = real(chunk, path)
        decoded.append(out.size)
        return out

    monkeypatch.setattr(rpg_text, "parse_chunk", counting)
    t = events["t"]
    w = src.window(int(t[10_000]), int(t[10_400]))
    assert w.size >= 400 and len(decoded) <= 3  # one or two chunks of 500 lines, not the file
    assert isinstance(src, event_stream.StreamedEventSource)


def test_unknown_event_file_type(tmp_path):
    with pytest.raises(InputError, match="unknown event file type"):
        open_events(tmp_path / "x.bin")
    with pytest.raises(InputError, match="not written by rgbde"):
        write_events(random_events(10), tmp_path / "x.aedat4")
