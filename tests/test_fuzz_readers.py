"""Property-based fuzzing of every file reader: damaged input gives a valid result or an
``InputError`` naming the file, never another exception, a crash or a changed input.

Each reader gets a small valid file (or folder) and hypothesis damages a copy of it:
random truncations, byte flips and overwritten runs, edits of shapes, dtypes, attributes
and JSON values, and files of another kind in its place. The reader's result, when
there is one, is also used (frames and events read), since lazy readers fail late.
Every input is hashed before and after: no reader may change it.

Profiles (tests/conftest.py): ``ci`` (default, fixed seed) runs the counts below;
``--hypothesis-profile thorough`` ten times as many.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from pathlib import Path

import h5py
import numpy as np
import pytest
from hypothesis import event, given, settings
from hypothesis import strategies as st

from rgbde.errors import InputError

DATA = Path(__file__).parent / "data"
MKV = DATA / "kinect" / "pyk4a_recording.mkv"
JPEG = DATA / "calib" / "boofcv_bumblebee2_chess" / "left01.jpg"
SENSOR = (346, 260)


def examples(n: int) -> int:
    """``n`` examples under the ``ci`` profile, scaled with the loaded profile's ``max_examples``."""
    return max(1, n * settings.default.max_examples // 100)


# --------------------------------------------------------------------------- the property


def digest(paths) -> dict:
    """SHA-256 of every file under ``paths`` (files or folders), by path."""
    out = {}
    for p in map(Path, paths):
        files = sorted(q for q in p.rglob("*") if q.is_file()) if p.is_dir() else [p]
        for q in files:
            if q.is_file() and not q.is_symlink():
                out[str(q)] = hashlib.sha256(q.read_bytes()).hexdigest()
    return out


def read_or_input_error(read, path, *, inputs=None):
    """Run ``read(path)``: it returns, or raises ``InputError`` whose ``where`` names ``path``
    (or a file inside it); ``inputs`` (default ``[path]``) are byte-identical afterwards.

    Returns the exception (or None), for the statistics in the test's note.
    """
    inputs = [path] if inputs is None else inputs
    before = digest(inputs)
    error = None
    try:
        read(path)
    except InputError as exc:
        error = exc
        assert str(path) in exc.where, f"InputError does not name {path}: {exc}"
    assert digest(inputs) == before, "the reader changed its input"
    event("InputError" if error is not None else "read without error")
    return error


def read_damaged(name: str, write, read, *, inputs: str = "path") -> None:
    """``write(path)`` a damaged file (or folder) ``name`` in a fresh folder, then ``read_or_input_error``
    (``inputs="all"``: every file of that folder must stay unchanged, not only ``path``)."""
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / name
        write(path)
        read_or_input_error(read, path, inputs=[Path(d)] if inputs == "all" else None)


def save_array(path: Path, value: np.ndarray) -> None:
    """``value`` as the only array of ``path`` (.npz or .npy by its suffix)."""
    with open(path, "wb") as f:
        np.savez(f, value) if path.suffix == ".npz" else np.save(f, value)


# --------------------------------------------------------------------------- damage


@st.composite
def damaged_bytes(draw, data: bytes) -> bytes:
    """``data`` truncated, with flipped bytes or an overwritten run, or a mix."""
    b = bytearray(data)
    kinds = draw(st.sets(st.sampled_from(["truncate", "flip", "run"]), min_size=1))
    if "flip" in kinds:
        for _ in range(draw(st.integers(1, 8))):
            i = draw(st.integers(0, len(b) - 1))
            b[i] ^= draw(st.integers(1, 255))
    if "run" in kinds:
        i = draw(st.integers(0, len(b) - 1))
        n = draw(st.integers(1, 64))
        b[i:i + n] = bytes([draw(st.sampled_from([0x00, 0xFF, 0x7F]))]) * len(b[i:i + n])
    if "truncate" in kinds:
        b = b[:draw(st.integers(0, len(b) - 1))]
    return bytes(b)


def _other_kinds() -> dict:
    """Bytes of files of other kinds, to be given where a reader expects its own."""
    import io

    npz, npy = io.BytesIO(), io.BytesIO()
    np.savez(npz, np.arange(12).reshape(3, 4))
    np.save(npy, np.arange(5.0))
    with tempfile.TemporaryDirectory() as d:
        with h5py.File(Path(d) / "x.h5", "w") as f:
            f["a"] = np.arange(4)
        h5 = (Path(d) / "x.h5").read_bytes()
    return {"empty": b"", "jpeg": JPEG.read_bytes(), "mkv head": MKV.read_bytes()[:4096], "npz": npz.getvalue(),
            "npy": npy.getvalue(), "hdf5": h5, "json": b'{"a": [1, 2]}', "text": b"1 2 3 4\nhello\n",
            "binary": bytes(range(256)) * 4}


OTHER_KINDS = _other_kinds()


def new_content(data: bytes):
    """Strategy: a damaged copy of ``data`` or a file of another kind."""
    return st.one_of(damaged_bytes(data), st.sampled_from(sorted(OTHER_KINDS)).map(OTHER_KINDS.get))


#: Replacement arrays for shape and dtype edits.
ARRAY_DTYPES = ["u1", "u2", "i8", "u8", "f4", "f8", "?", "S3", "c8", [("a", "i4"), ("b", "f4")]]


@st.composite
def arrays(draw) -> np.ndarray:
    dtype = np.dtype(draw(st.sampled_from(ARRAY_DTYPES)))
    shape = tuple(draw(st.lists(st.integers(0, 5), max_size=4)))
    n = int(np.prod(shape))
    fill = draw(st.sampled_from(["zeros", "ramp", "big", "nan"]))
    a = np.zeros(shape, dtype=dtype)
    if dtype.names is None and dtype.kind != "S" and n:
        values = {"zeros": np.zeros(n), "ramp": np.arange(n)[::-1], "big": np.full(n, 1e30),
                  "nan": np.full(n, np.nan)}[fill]
        with np.errstate(all="ignore"):
            a = values.astype(dtype).reshape(shape)
    return a


json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**70), 2**70) | st.floats(allow_nan=True) | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=6), inner, max_size=4),
    max_leaves=12,
)


def _json_paths(node, prefix=()):
    yield prefix
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _json_paths(v, prefix + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _json_paths(v, prefix + (i,))


@st.composite
def edited_json(draw, obj):
    """``obj`` with one value replaced by a random JSON value, or deleted."""
    obj = json.loads(json.dumps(obj))
    paths = [p for p in _json_paths(obj) if p]
    path = draw(st.sampled_from(paths))
    parent = obj
    for k in path[:-1]:
        parent = parent[k]
    if draw(st.booleans()) and isinstance(parent, dict):
        del parent[path[-1]]
    else:
        parent[path[-1]] = draw(json_values)
    return json.dumps(obj).encode()


def json_content(obj):
    text = json.dumps(obj, indent=1).encode()
    return st.one_of(edited_json(obj), new_content(text))


# --------------------------------------------------------------------------- HDF5 edits


def _h5_objects(path: Path) -> tuple[list[str], list[tuple[str, str]]]:
    datasets, attrs = [], []
    with h5py.File(path, "r") as f:
        def visit(name, obj):
            if isinstance(obj, h5py.Dataset):
                datasets.append(name)
            attrs.extend((name, a) for a in obj.attrs)
        f.visititems(visit)
        attrs.extend(("/", a) for a in f.attrs)
    return datasets, attrs


@st.composite
def h5_edit(draw, path: Path):
    """A function that edits an HDF5 file in place: a dataset replaced (shape, dtype), deleted or
    made a group, or an attribute replaced or deleted."""
    datasets, attrs = _h5_objects(path)
    target = draw(st.sampled_from(["dataset"] * 3 + ["attr"] * (1 if attrs else 0)))
    if target == "dataset":
        name = draw(st.sampled_from(datasets))
        how = draw(st.sampled_from(["array", "array", "delete", "group", "resize"]))
        value = draw(arrays()) if how == "array" else None
        factor = draw(st.sampled_from([0, 0.5, 2])) if how == "resize" else None

        def edit(f):
            old = f[name]
            if how == "resize":
                data = old[...]
                n = int(data.shape[0] * factor) if data.ndim else 0
                new = np.resize(data, (n,) + data.shape[1:]) if data.ndim else data
                del f[name]
                f[name] = new
                return
            del f[name]
            if how == "array":
                f[name] = value
            elif how == "group":
                f.create_group(name)
        return edit
    owner, key = draw(st.sampled_from(attrs))
    how = draw(st.sampled_from(["delete", "int", "big", "text", "array", "json"]))
    value = {"int": np.int64(-5), "big": 1e30, "text": "not json {", "array": np.arange(3.0),
             "json": json.dumps(draw(json_values)), "delete": None}[how]

    def edit(f):
        obj = f[owner]
        if how == "delete":
            del obj.attrs[key]
        else:
            obj.attrs[key] = value
    return edit


def h5_damage(path: Path):
    """Strategy: (new bytes or None, edit function or None) for a copy of the HDF5 file ``path``."""
    data = path.read_bytes()
    return st.one_of(st.tuples(new_content(data), st.none()), st.tuples(st.none(), h5_edit(path)))


def apply_h5_damage(src: Path, dst: Path, damage) -> None:
    content, edit = damage
    if content is not None:
        dst.write_bytes(content)
        return
    shutil.copyfile(src, dst)
    with h5py.File(dst, "a") as f:
        edit(f)


# --------------------------------------------------------------------------- inputs (built once)


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz")


def tiny_sequence():
    from test_io_bad_input import make_sequence

    return make_sequence()


def random_events(n: int, *, seed: int, span_us: int = 90_000) -> np.ndarray:
    from test_recordings_events import random_events as events

    return events(n, seed=seed, span_us=span_us)


@pytest.fixture(scope="module")
def h5_sequence(work):
    from rgbde.io import save_sequence

    return save_sequence(tiny_sequence(), work / "seq.h5")


@pytest.fixture(scope="module")
def paper_folder(work):
    from rgbde.io import save_sequence

    return save_sequence(tiny_sequence(), work / "paper", layout="paper")


def use_sequence(seq) -> None:
    """Read what a command would: a frame, a window of events, all events."""
    with seq:
        seq.frame(0)
        seq.frame(seq.num_frames - 1)
        t0 = int(np.asarray(seq.frame_t_us)[0])
        seq.events_between(t0, t0 + 20_000)
        seq.event_array()


def load_and_use(path) -> None:
    from rgbde.io import load_sequence

    use_sequence(load_sequence(path))


# --------------------------------------------------------------------------- sequences


def test_h5_sequence_fixture_reads(h5_sequence):
    load_and_use(h5_sequence)  # the undamaged file is valid: the fuzzing starts from a good input


@settings(max_examples=examples(120))
@given(data=st.data())
def test_fuzz_h5_sequence(h5_sequence, data):
    damage = data.draw(h5_damage(h5_sequence))
    for read in (load_and_use, load_and_use_eager):
        read_damaged("seq.h5", lambda p: apply_h5_damage(h5_sequence, p, damage), read)


def load_and_use_eager(path) -> None:
    from rgbde.io import load_sequence

    use_sequence(load_sequence(path, lazy=False))


def _paper_files(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


@st.composite
def paper_damage(draw, folder: Path):
    name = draw(st.sampled_from(_paper_files(folder)))
    data = (folder / name).read_bytes()
    how = draw(st.sampled_from(["bytes", "bytes", "array", "delete"] + (["json"] if name.endswith(".json") else [])))
    if how == "bytes":
        return name, "bytes", draw(new_content(data))
    if how == "array":
        return name, "array", draw(arrays())
    if how == "json":
        return name, "bytes", draw(edited_json(json.loads(data)))
    return name, "delete", None


def test_paper_folder_fixture_reads(paper_folder):
    load_and_use(paper_folder)


@settings(max_examples=examples(120))
@given(data=st.data())
def test_fuzz_paper_folder(paper_folder, data):
    name, how, value = data.draw(paper_damage(paper_folder))

    def write(folder):
        shutil.copytree(paper_folder, folder)
        target = folder / name
        if how == "bytes":
            target.write_bytes(value)
        elif how == "delete":
            target.unlink()
        else:
            save_array(target, value)

    read_damaged("seq", write, load_and_use)


# --------------------------------------------------------------------------- recordings


@pytest.fixture(scope="module")
def dsec_file(work):
    from rgbde.recordings import write_events_h5

    return write_events_h5(random_events(400, seed=0), work / "events.h5", width=SENSOR[0], height=SENSOR[1])


def read_event_file(path) -> None:
    from rgbde.recordings import inspect_recording, open_events, read_events

    src = open_events(path)
    lo, hi = src.t_range
    src.window(lo, lo + 5_000)
    src.slice(0, 10)
    read_events(path)
    inspect_recording(path)


def test_dsec_fixture_reads(dsec_file):
    read_event_file(dsec_file)


@settings(max_examples=examples(120))
@given(data=st.data())
def test_fuzz_dsec_h5(dsec_file, data):
    damage = data.draw(h5_damage(dsec_file))
    read_damaged("events.h5", lambda p: apply_h5_damage(dsec_file, p, damage), read_event_file)


@pytest.fixture(scope="module")
def text_file(work):
    from rgbde.recordings import write_events

    return write_events(random_events(200, seed=1), work / "events.txt", sensor_size=SENSOR)


text_tokens = st.sampled_from(["0.5", "1", "0", "-1", "2", "1e30", "-1e30", "nan", "inf", "40", "3.5", "x", "",
                               "65536", "#", "9e12", "1e-7"])


@st.composite
def edited_text(draw, data: bytes) -> bytes:
    lines = data.split(b"\n")
    i = draw(st.integers(0, len(lines) - 1))
    lines[i] = " ".join(draw(st.lists(text_tokens, max_size=5))).encode()
    return b"\n".join(lines)


def test_text_fixture_reads(text_file):
    read_event_file(text_file)


@settings(max_examples=examples(120))
@given(data=st.data())
def test_fuzz_text_events(text_file, data):
    raw = text_file.read_bytes()
    content = data.draw(st.one_of(new_content(raw), edited_text(raw)))
    read_damaged("events.txt", lambda p: p.write_bytes(content), read_event_file)


@pytest.fixture(scope="module")
def aedat4_file(work):
    pytest.importorskip("dv_processing")
    from test_recordings_events import write_aedat4_with_dv

    rng = np.random.default_rng(2)
    frames = [(1_000_000 + k * 50_000, rng.integers(0, 256, (SENSOR[1], SENSOR[0]), dtype=np.uint8)) for k in range(2)]
    return write_aedat4_with_dv(work / "rec.aedat4", random_events(600, seed=2, span_us=100_000), packet=200,
                                triggers=1_000_000 + 33_333 * np.arange(3), frames=frames)


def read_aedat4(path) -> None:
    from rgbde.recordings import iter_aedat4_frames, read_aedat4_triggers

    read_event_file(path)
    read_aedat4_triggers(path)
    for _ in iter_aedat4_frames(path):
        pass


def test_aedat4_fixture_reads(aedat4_file):
    read_aedat4(aedat4_file)


@settings(max_examples=examples(120))
@given(data=st.data())
def test_fuzz_aedat4(aedat4_file, data):
    content = data.draw(new_content(aedat4_file.read_bytes()))
    read_damaged("rec.aedat4", lambda p: p.write_bytes(content), read_aedat4)


def read_mkv(path) -> None:
    from rgbde.recordings.mkv import KinectRecording
    from rgbde.recordings.summary import inspect_recording

    rec = KinectRecording(path)
    if rec.has_calibration:
        rec.calibration
    rec.count()
    for cap in rec.captures():
        pass
    inspect_recording(path)


def test_mkv_fixture_reads():
    read_mkv(MKV)


@settings(max_examples=examples(80))
@given(data=st.data())
def test_fuzz_mkv(data):
    content = data.draw(new_content(MKV.read_bytes()))
    read_damaged("rec.mkv", lambda p: p.write_bytes(content), read_mkv)


# --------------------------------------------------------------------------- rig, camera and object files


def _rig_json() -> dict:
    from rgbde.geometry import CameraModel, pose_from_rotvec_translation
    from rgbde.recordings.rig_file import rig_dict

    T = pose_from_rotvec_translation(np.array([0.0, 0.02, 0.0]), np.array([0.05, 0.0, 0.0]))
    d = rig_dict(event_camera=CameraModel(346, 260, 250.0, 250.0, 172.5, 129.5, "k1k2", (0.1, -0.02)),
                 rgb_camera=CameraModel(64, 48, 60.0, 60.0, 31.5, 23.5), T_event_rgb=T,
                 sync={"fps": 30, "delta_frames": 7, "event_t0_us": 0})
    d["cameras"]["rgb"]["fx"] = 60.0  # the calibration's flat keys beside the camera entry
    return d


def read_rig(path) -> None:
    from rgbde.calib.io import load_camera, load_rig
    from rgbde.recordings.rig_file import load_rig_file

    rig = load_rig_file(path)
    rig.resolve(None) if "depth" in rig.cameras else None
    load_rig(path)
    load_camera(path, name="event")


def test_rig_fixture_reads(tmp_path):
    path = tmp_path / "rig.json"
    path.write_text(json.dumps(_rig_json()))
    read_rig(path)


@settings(max_examples=examples(200))
@given(content=json_content(_rig_json()))
def test_fuzz_rig_json(content):
    read_damaged("rig.json", lambda p: p.write_bytes(content), read_rig)


RIG_CONFIG = {"board": {"type": "chessboard", "cols": 6, "rows": 4, "square_m": 0.03}, "reference": "depth",
              "pair_by": "number", "model": "auto", "refine_intrinsics": True,
              "cameras": {"depth": {"images": "ir/*.png", "model": "rational"}, "rgb": {"images": "rgb/*.jpg"}},
              "check": {"events": "check/events.npz", "rgb_image": "check/rgb.png", "event_camera": "rgb",
                        "rgb_camera": "rgb", "distance_m": 0.8}}


def test_rig_config_fixture_reads(tmp_path):
    from rgbde.calib.rig_config import load_rig_config

    (tmp_path / "rig.json").write_text(json.dumps(RIG_CONFIG))
    assert load_rig_config(tmp_path / "rig.json").reference == "depth"


@settings(max_examples=examples(120))
@given(content=json_content(RIG_CONFIG), suffix=st.sampled_from([".json", ".yaml"]))
def test_fuzz_rig_config(content, suffix):
    from rgbde.calib.rig_config import load_rig_config

    read_damaged("rig" + suffix, lambda p: p.write_bytes(content), load_rig_config)


TETRAHEDRON = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n"


@pytest.fixture(scope="module")
def object_folder(work):
    from rgbde.assets.object_model import write_object_description

    folder = work / "obj"
    folder.mkdir()
    (folder / "tet.obj").write_bytes(TETRAHEDRON)
    write_object_description(folder / "tet.obj", 0.1, name="tet")
    return folder


def read_object(folder) -> None:
    from rgbde.assets import object_model

    try:
        object_model.load_object(folder)
    finally:
        object_model._CACHE.clear()


def test_object_fixture_reads(object_folder):
    read_object(object_folder)


mesh_values = st.sampled_from(["/etc/hostname", "../tet.obj", "sub/../tet.obj", "object.json", "", ".",
                               "link.obj", "tet.obj/", "nope.obj"])


@settings(max_examples=examples(160))
@given(data=st.data())
def test_fuzz_object_json(object_folder, data):
    info = json.loads((object_folder / "object.json").read_text())
    with_mesh = mesh_values.map(lambda m: json.dumps({**info, "mesh": m}).encode())
    content = data.draw(st.one_of(json_content(info), with_mesh))

    def write(folder):
        shutil.copytree(object_folder, folder)
        (folder.parent / "tet.obj").write_bytes(TETRAHEDRON)  # a mesh just outside the folder
        os.symlink(folder.parent / "tet.obj", folder / "link.obj")
        (folder / "object.json").write_bytes(content)

    read_damaged("obj", write, read_object, inputs="all")


# --------------------------------------------------------------------------- calibration inputs


@pytest.fixture(scope="module")
def calib_inputs(work):
    """A board image (PNG and JPEG), a depth map (16-bit PNG, .npy), events (.npz), timestamps (.txt, .npy)."""
    import cv2

    from rgbde.calib.synthetic import render_board_image
    from rgbde.calib.targets import Chessboard
    from rgbde.geometry import CameraModel, make_pose

    cam = CameraModel(160, 120, 150.0, 150.0, 79.5, 59.5)
    board = Chessboard(4, 3, 0.03)
    image = render_board_image(cam, make_pose(np.eye(3), np.array([-0.045, -0.03, 0.5])), board)
    d = work / "calib"
    d.mkdir()
    cv2.imwrite(str(d / "board.png"), image)
    cv2.imwrite(str(d / "board.jpg"), image)
    cv2.imwrite(str(d / "depth.png"), np.full((12, 16), 800, np.uint16))
    np.save(d / "depth.npy", np.full((12, 16), 0.8, np.float32))
    np.savez(d / "events.npz", x=np.array([1, 2]), y=np.array([3, 4]), t=np.array([10, 20]), p=np.array([1, 0]))
    np.savez(d / "fevents.npz", np.array([[10, 1, 2, 1], [20, 3, 4, -1]]))
    (d / "ts.txt").write_text("0\n33333\n66666\n")
    np.save(d / "ts.npy", np.array([0, 33_333, 66_666]))
    return {"board": board, "dir": d}


def calib_reader(name: str, board):
    from rgbde.calib.io import load_events_file, load_timestamps_us, read_depth_map
    from rgbde.calib.targets import detect_files

    if name.startswith("board"):
        return lambda p: detect_files([str(p)], board)
    if name.startswith("depth"):
        return read_depth_map
    if name.startswith(("events", "fevents")):
        return load_events_file
    return load_timestamps_us


CALIB_FILES = ["board.png", "board.jpg", "depth.png", "depth.npy", "events.npz", "fevents.npz", "ts.txt", "ts.npy"]


def test_calibration_fixtures_read(calib_inputs):
    for name in CALIB_FILES:
        calib_reader(name, calib_inputs["board"])(calib_inputs["dir"] / name)
    det = calib_reader("board.png", calib_inputs["board"])(calib_inputs["dir"] / "board.png")
    assert det[0].ok  # the board is found in the undamaged image


@settings(max_examples=examples(200))
@given(data=st.data())
def test_fuzz_calibration_inputs(calib_inputs, data):
    name = data.draw(st.sampled_from(CALIB_FILES))
    raw = (calib_inputs["dir"] / name).read_bytes()
    if name.endswith((".npy", ".npz")):
        content = data.draw(st.one_of(new_content(raw), arrays()))
    else:
        content = data.draw(new_content(raw))

    def write(path):
        save_array(path, content) if isinstance(content, np.ndarray) else path.write_bytes(content)

    read_damaged(name, write, calib_reader(name, calib_inputs["board"]))
