"""Readers that must not be fooled (issue 26, items 6, 7, 9, 10): one test per defect.

* HDF5 files whose objects read other files (external links, external raw
  storage, virtual datasets, soft links) are refused, naming the file, and the
  other file is never read;
* ``object.json``'s mesh must lie inside the object's folder;
* ``calibrate stereo`` with a wrong camera folder is refused, not answered;
* truncated JPEGs, files of the wrong kind and timestamps beyond int64 are named
  for what they are;
* bad shapes, dtypes and attributes in HDF5 files are ``InputError``s, not tracebacks.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil

import h5py
import numpy as np
import pytest

from rgbde.errors import InputError

from test_io_bad_input import make_sequence, raises_naming

DATA = os.path.join(os.path.dirname(__file__), "data")
JPEG = os.path.join(DATA, "calib", "boofcv_bumblebee2_chess", "left01.jpg")


def sha(path) -> str:
    return hashlib.sha256(open(path, "rb").read()).hexdigest()


# --------------------------------------------------------------------------- HDF5 that reads other files


@pytest.fixture
def secret(tmp_path):
    """A file of the user's that a crafted HDF5 file tries to read, and an HDF5 file holding frames."""
    path = tmp_path / "secret.bin"
    path.write_bytes(bytes(range(256)) * 64)
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f["rgb"] = np.full((4, 12, 16, 3), 7, np.uint8)
        f["flat"] = np.full(4000, 7, np.uint16)
    return path, other


def _crafted(tmp_path, kind: str, secret_path, other_path, *, base="sequence"):
    """A valid rgbde sequence (or DSEC event file) with one dataset replaced by a link of ``kind``."""
    from rgbde.io import save_sequence
    from rgbde.recordings import write_events_h5

    path = tmp_path / f"{kind}.h5"
    seq = make_sequence()
    if base == "sequence":
        save_sequence(seq, path)
        name = "frames/rgb"
    else:
        write_events_h5(seq.events, path, width=40, height=30)
        name = "events/x"
    with h5py.File(path, "a") as f:
        shape, dtype = f[name].shape, f[name].dtype
        del f[name]
        src_name, src_shape = ("rgb", (4, 12, 16, 3)) if base == "sequence" else ("flat", (4000,))
        if kind == "external_link":
            f[name] = h5py.ExternalLink(str(other_path), "/" + src_name)
        elif kind == "external_storage":
            f.create_dataset(name, shape, dtype, external=[(str(secret_path), 0, h5py.h5f.UNLIMITED)])
        elif kind == "virtual":
            layout = h5py.VirtualLayout(shape=shape, dtype=dtype)
            source = h5py.VirtualSource(str(other_path), src_name, shape=src_shape)
            layout[...] = source[tuple(slice(0, n) for n in shape)]
            f.create_virtual_dataset(name, layout)
        elif kind == "soft_link":
            f[name + "_data"] = np.zeros(shape, dtype)
            f[name] = h5py.SoftLink("/" + name + "_data")
    return path


@pytest.mark.parametrize("kind, words", [
    ("external_link", ["/frames/rgb is an external link", "other.h5"]),
    ("external_storage", ["/frames/rgb stores its bytes in external file", "secret.bin"]),
    ("virtual", ["/frames/rgb is a virtual dataset", "other.h5"]),
    ("soft_link", ["/frames/rgb is a soft link"]),
])
def test_sequence_that_reads_other_files_is_refused(tmp_path, secret, kind, words):
    """Before: external storage and virtual datasets were followed (the secret's bytes became frames)."""
    from rgbde.io import load_sequence

    path = _crafted(tmp_path, kind, *secret)
    before = sha(path), sha(secret[0])
    for lazy in (True, False):
        with raises_naming(path, *words, "self-contained"):
            load_sequence(path, lazy=lazy)
    assert (sha(path), sha(secret[0])) == before


@pytest.mark.parametrize("kind", ["external_link", "external_storage", "virtual", "soft_link"])
def test_dsec_event_file_that_reads_other_files_is_refused(tmp_path, secret, kind):
    from rgbde.recordings import inspect_recording, open_events

    path = _crafted(tmp_path, kind, *secret, base="dsec")
    with raises_naming(path, "/events/x", "self-contained"):
        open_events(path)
    with raises_naming(path, "/events/x", "self-contained"):
        inspect_recording(path)


def test_inspect_png_of_a_crafted_sequence_exits_2_and_writes_nothing(tmp_path, secret, capsys):
    from rgbde.cli.main import main

    path = _crafted(tmp_path, "external_storage", *secret)
    png = tmp_path / "panel.png"
    try:
        rc = main(["inspect", str(path), "--png", str(png)])
    except SystemExit as exc:
        rc = exc.code
    err = capsys.readouterr().err
    assert rc == 2 and "stores its bytes in external file" in err and str(path) in err, err
    assert len(err.strip().splitlines()) == 1, err
    assert not png.exists()


def test_hard_link_loops_are_walked_once(tmp_path):
    """A group hard-linked into itself is legal HDF5: the check must end, and the file reads."""
    from rgbde.io import load_sequence, save_sequence

    path = save_sequence(make_sequence(), tmp_path / "loop.h5")
    with h5py.File(path, "a") as f:
        f["frames/again"] = f["frames"]
    with load_sequence(path) as seq:
        assert seq.num_frames == 4


# --------------------------------------------------------------------------- object meshes


TETRAHEDRON = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n"


@pytest.fixture
def user_object(tmp_path):
    from rgbde.assets.object_model import write_object_description

    folder = tmp_path / "obj"
    folder.mkdir()
    (folder / "tet.obj").write_bytes(TETRAHEDRON)
    write_object_description(folder / "tet.obj", 0.1, name="tet")
    (tmp_path / "outside.obj").write_bytes(TETRAHEDRON)
    return folder


def _with_mesh(folder, mesh) -> None:
    from rgbde.assets import object_model

    path = folder / "object.json"
    info = json.loads(path.read_text())
    info["mesh"] = mesh
    path.write_text(json.dumps(info))
    object_model._CACHE.clear()


@pytest.mark.parametrize("mesh, words", [
    ("ABSOLUTE", ["is an absolute path"]),
    ("../outside.obj", ["steps out of the object's folder with '..'"]),
    ("link.obj", ["is a link to", "outside the object's folder"]),
])
def test_object_mesh_outside_its_folder_is_refused(user_object, mesh, words):
    """Before: any file named by ``mesh`` was read (and rendered into every output)."""
    from rgbde.assets import load_object

    outside = user_object.parent / "outside.obj"
    if mesh == "ABSOLUTE":
        mesh = str(outside)
    if mesh == "link.obj":
        os.symlink(outside, user_object / "link.obj")
    _with_mesh(user_object, mesh)
    with raises_naming(user_object / "object.json", *words):
        load_object(user_object)


def test_object_mesh_inside_its_folder_still_loads(user_object):
    from rgbde.assets import load_object

    (user_object / "meshes").mkdir()
    shutil.move(user_object / "tet.obj", user_object / "meshes" / "tet.obj")
    os.symlink("meshes/tet.obj", user_object / "link.obj")  # a link that stays inside is fine
    for mesh in ("meshes/tet.obj", "link.obj", "./meshes/tet.obj"):
        _with_mesh(user_object, mesh)
        assert abs(load_object(user_object).diameter_m - 0.1) < 1e-6


# --------------------------------------------------------------------------- stereo with a wrong folder


@pytest.fixture(scope="module")
def stereo_rig():
    from rgbde.calib.synthetic import default_cameras, make_synthetic_rig

    cams = default_cameras()
    return make_synthetic_rig(n_views=13, noise_px=0.1, seed=5, cameras={k: cams[k] for k in ("depth", "rgb")},
                              require_all=True)


def _shuffled(rig, n_shuffled: int) -> dict:
    """The rig's observations with the first ``n_shuffled`` views of ``rgb`` paired with other views
    (a cyclic shift: as if the rgb folder held other captures, or its files were numbered otherwise)."""
    obs = {c: dict(v) for c, v in rig.observations.items()}
    views = sorted(obs["rgb"])[:n_shuffled]
    obs["rgb"].update({v: rig.observations["rgb"][w] for v, w in zip(views, views[1:] + views[:1])})
    return obs


def test_stereo_with_a_wrong_camera_folder_is_refused(stereo_rig):
    """Before: 12 of 13 shared views were dropped and a baseline of 0.54 m (truth 0.03 m) reported."""
    from rgbde.calib.extrinsics import calibrate_rig

    assert len(stereo_rig.observations["rgb"]) == 13
    with raises_naming("rgb images", "only 1 of the 13 views shared with camera depth",
                            "consistent", "need 2"):
        calibrate_rig(_shuffled(stereo_rig, 13), dict(stereo_rig.cameras), reference="depth",
                      target=stereo_rig.target, refine_intrinsics=False)


def test_stereo_camera_keeps_at_least_min_views(stereo_rig):
    """10 of 13 views mis-paired: 3 agree (enough to place the camera), but 3 < --min-views 4."""
    from rgbde.calib.extrinsics import calibrate_rig

    with raises_naming("rgb images", "keeps 3 views after leaving out 10 of the 13", "need at least 4"):
        calibrate_rig(_shuffled(stereo_rig, 10), dict(stereo_rig.cameras), reference="depth",
                      target=stereo_rig.target, refine_intrinsics=False, min_views=4)


def test_stereo_with_one_mis_paired_view_still_calibrates(stereo_rig):
    """Two views swapped: both are left out with a warning, and the baseline is the truth's."""
    from rgbde.calib.extrinsics import calibrate_rig
    from rgbde.geometry import translation_error_m

    result = calibrate_rig(_shuffled(stereo_rig, 2), dict(stereo_rig.cameras), reference="depth",
                           target=stereo_rig.target, refine_intrinsics=False)
    assert sorted(result.excluded) == ["rgb/0", "rgb/1"]
    assert translation_error_m(result.T("rgb", "depth"), stereo_rig.T("rgb", "depth")) < 0.001


# --------------------------------------------------------------------------- messages that say what is wrong


@pytest.fixture
def truncated_jpeg(tmp_path):
    data = open(JPEG, "rb").read()
    path = tmp_path / "left01.jpg"
    path.write_bytes(data[:len(data) // 2])
    return path


def test_truncated_jpeg_is_named_as_truncated(truncated_jpeg):
    """Before: OpenCV decoded half a grey image, and the error blamed --board."""
    from rgbde.calib.targets import Chessboard, detect_files, read_image

    with raises_naming(truncated_jpeg, "truncated or damaged JPEG"):
        read_image(truncated_jpeg)
    with raises_naming(truncated_jpeg, "truncated or damaged JPEG"):
        detect_files([str(truncated_jpeg)], Chessboard(5, 7, 0.03))


def test_calibrate_intrinsics_on_truncated_jpegs_names_the_file(tmp_path, truncated_jpeg, capsys):
    from rgbde.cli.main import main

    for k in range(2, 6):
        shutil.copy(os.path.join(DATA, "calib", "boofcv_bumblebee2_chess", f"left0{k}.jpg"), tmp_path)
    try:
        rc = main(["calibrate", "intrinsics", "--images", str(tmp_path / "*.jpg"), "--board", "5x7",
                   "--square", "0.03", "--out", str(tmp_path / "cam.json")])
    except SystemExit as exc:
        rc = exc.code
    err = capsys.readouterr().err
    assert rc == 2 and str(truncated_jpeg) in err and "truncated" in err and "--board" not in err, err


def test_jpeg_given_as_events_is_not_an_events_file(tmp_path):
    """Before: "contains pickled data ... allow_pickle"."""
    from rgbde.calib.io import load_events_file
    from rgbde.recordings import read_events

    for name in ("photo.npz", "photo.npy", "photo.jpg"):
        path = tmp_path / name
        shutil.copy(JPEG, path)
        with raises_naming(path, "is not an events file of a known kind", "not a numpy .npy or .npz file",
                                "starts with b'\\xff\\xd8"):
            load_events_file(path)
    with raises_naming(tmp_path / "photo.npz", "not a numpy .npz file"):
        read_events(tmp_path / "photo.npz")


@pytest.mark.parametrize("where", ["timestamps.npy", "timestamps.txt", "events.npz", "fevents.npz",
                                   "events.txt", "ts_frames.npz"])
def test_timestamps_beyond_int64_are_named_with_their_value(tmp_path, where):
    """Before: 1e30 was cast to int64 (-9223372036854775808) and the error spoke of a negative time."""
    from rgbde.calib.io import load_events_file, load_timestamps_us
    from rgbde.io import load_sequence, save_sequence
    from rgbde.recordings import read_events

    path = tmp_path / where
    if where == "timestamps.npy":
        np.save(path, np.array([0.0, 1e30]))
        read, words = load_timestamps_us, ["entry 1 is 1e+30 us", "beyond the range of int64"]
    elif where == "timestamps.txt":
        path.write_text("0\n1e30\n")
        read, words = load_timestamps_us, ["entry 1 is 1e+30 us", "beyond the range of int64"]
    elif where == "events.npz":
        np.savez(path, x=np.array([1, 2]), y=np.array([1, 2]), t=np.array([0.0, 1e30]), p=np.array([1, 0]))
        read, words = load_events_file, ["event timestamps: entry 1 is 1e+30 us"]
    elif where == "fevents.npz":
        np.savez(path, np.array([[0.0, 1, 2, 1], [1e30, 1, 2, 1]]))
        read, words = read_events, ["event timestamps: entry 1 is 1e+30 us"]
    elif where == "events.txt":
        path.write_text("0.5 1 2 1\n1e30 1 2 0\n")
        read, words = read_events, ["line 2: timestamp 1e+30 s is beyond the range of int64"]
    else:
        folder = save_sequence(make_sequence(), tmp_path / "seq", layout="paper")
        path = folder / where
        np.savez(path, np.array([0.0, 1.0, 2.0, 1e30]))
        read, words = load_sequence, ["frame timestamps: entry 3 is 1e+30 us"]
    with raises_naming(path, *words):
        read(path if where != "ts_frames.npz" else path.parent)


# --------------------------------------------------------------------------- shapes, dtypes, attributes


def _edited(tmp_path, edit, *, base="sequence"):
    from rgbde.io import save_sequence
    from rgbde.recordings import write_events_h5

    path = tmp_path / "edited.h5"
    seq = make_sequence()
    if base == "sequence":
        save_sequence(seq, path)
    else:
        write_events_h5(seq.events, path, width=40, height=30)
    with h5py.File(path, "a") as f:
        edit(f)
    return path


def _replace(name, value):
    def edit(f):
        del f[name]
        f[name] = value
    return edit


def _set_attr(owner, key, value):
    def edit(f):
        f[owner].attrs[key] = value
    return edit


@pytest.mark.parametrize("edit, words", [
    (_replace("frames/rgb", np.uint8(3)), ["/frames/rgb must be 4-D", "got shape ()"]),
    (_replace("frames/depth", np.zeros((4, 12, 16), "S2")), ["/frames/depth must be 3-D of kind 'f'", "dtype |S2"]),
    (_replace("frames/t_us", np.zeros((4, 1), np.float64)), ["/frames/t_us must be 1-D"]),
    (_replace("events/t", np.zeros(300, [("a", "i4")])), ["/events/t must be 1-D of kind 'iu'"]),
    (_replace("events/ms_to_idx", np.arange(4.0)), ["/events/ms_to_idx must be 1-D of kind 'iu'"]),
    (_set_attr("events", "t_offset_us", "not a number"), ["t_offset_us must be one integer"]),
    (_set_attr("/", "format_version", np.arange(3)), ["format_version must be one integer"]),
    (_set_attr("/", "format", np.array([1, 2])), ["is not an rgbde sequence file"]),
])
def test_bad_shapes_and_attributes_of_a_sequence_are_input_errors(tmp_path, edit, words):
    """Before: ValueError ("Illegal slicing argument for scalar dataspace", "invalid literal for int()")."""
    from rgbde.io import load_sequence

    path = _edited(tmp_path, edit)
    for lazy in (True, False):
        with raises_naming(path, *words):
            load_sequence(path, lazy=lazy)


@pytest.mark.parametrize("edit, words", [
    (_replace("t_offset", np.arange(3)), ["/t_offset must be one integer"]),
    (_replace("t_offset", np.float64(1.5)), ["/t_offset must be one integer"]),
    (_replace("ms_to_idx", np.zeros((2, 2), np.uint64)), ["/ms_to_idx must be 1-D"]),
    (_set_attr("/", "width", "wide"), ["attribute width must be one integer"]),
    (_set_attr("/", "height", -3), ["sensor size (attributes width, height) must be positive"]),
    (_replace("t_offset", np.int64(2**63 - 10)), ["(t plus /t_offset) are not sorted or do not fit int64"]),
])
def test_bad_shapes_and_attributes_of_a_dsec_file_are_input_errors(tmp_path, edit, words):
    """Before: TypeError ("only 0-dimensional arrays can be converted to Python scalars"), ValueError."""
    from rgbde.recordings import open_events

    path = _edited(tmp_path, edit, base="dsec")
    with raises_naming(path, *words):
        open_events(path)


def test_mkv_with_a_tag_that_is_not_utf8_is_an_input_error(tmp_path):
    """Before: UnicodeDecodeError from PyAV."""
    from rgbde.recordings.mkv import KinectRecording

    data = bytearray(open(os.path.join(DATA, "kinect", "pyk4a_recording.mkv"), "rb").read())
    i = data.index(b"Azure Kinect")
    data[i] = 0xEC  # a UTF-8 lead byte followed by ASCII: not UTF-8
    path = tmp_path / "bad_tag.mkv"
    path.write_bytes(bytes(data))
    with raises_naming(path, "UTF-8"):
        KinectRecording(path)


def test_mkv_with_a_bad_integer_tag_is_an_input_error(tmp_path):
    from rgbde.recordings.mkv import KinectRecording

    data = bytearray(open(os.path.join(DATA, "kinect", "pyk4a_recording.mkv"), "rb").read())
    i = data.index(b"336277000")  # K4A_START_OFFSET_NS
    data[i:i + 3] = b"x3x"
    path = tmp_path / "bad_offset.mkv"
    path.write_bytes(bytes(data))
    with raises_naming(path, "tag K4A_START_OFFSET_NS must be an integer [ns], got 'x3x277000'"):
        KinectRecording(path)


@pytest.fixture
def aedat4_bytes(tmp_path):
    pytest.importorskip("dv_processing")
    from test_recordings_events import random_events, write_aedat4_with_dv

    path = write_aedat4_with_dv(tmp_path / "ok.aedat4", random_events(500, seed=3), packet=250)
    return path.read_bytes()


def _aedat4_packets_start(data: bytes) -> int:
    import struct

    return 18 + struct.unpack_from("<I", data, 14)[0]  # magic + CRLF, uint32 header size, the header


def test_aedat4_header_description_that_is_not_utf8_is_refused_before_decoding(tmp_path, aedat4_bytes):
    """Before: the decoder panicked (PanicException, a BaseException), or with other damage aborted
    the whole process ("panic in a destructor during cleanup")."""
    from rgbde.recordings import read_aedat4_events

    data = bytearray(aedat4_bytes)
    i = data.index(b'<node name="outInfo"')
    data[i + 1] = 0xFF  # not UTF-8
    path = tmp_path / "bad_header.aedat4"
    path.write_bytes(bytes(data))
    with raises_naming(path, "header's description is not UTF-8 XML"):
        read_aedat4_events(path)


def test_aedat4_packet_larger_than_the_file_is_refused_before_decoding(tmp_path, aedat4_bytes):
    from rgbde.recordings import read_aedat4_events

    data = bytearray(aedat4_bytes)
    at = _aedat4_packets_start(data)
    data[at + 4:at + 8] = (0xFFFFFFF0).to_bytes(4, "little")  # the first packet's size
    path = tmp_path / "huge_packet.aedat4"
    path.write_bytes(bytes(data))
    with raises_naming(path, f"the packet at byte {at} declares 4294967280 bytes"):
        read_aedat4_events(path)


def test_eager_load_of_a_sequence_whose_meta_is_not_an_object(tmp_path):
    """Before: TypeError ("'NoneType' object is not iterable") from copying meta before the checks."""
    from rgbde.io import load_sequence

    path = _edited(tmp_path, _set_attr("/", "meta", "null"))
    for lazy in (True, False):
        with raises_naming(path, "meta must be a dict, got NoneType"):
            load_sequence(path, lazy=lazy)


def test_npz_member_of_an_unknown_zip_version_is_named(tmp_path):
    """Before: NotImplementedError ("zip file version 25.5") from zipfile."""
    from rgbde.calib.io import load_events_file

    path = tmp_path / "events.npz"
    np.savez(path, np.array([[10, 1, 2, 1], [20, 3, 4, -1]]))
    data = bytearray(path.read_bytes())
    data[data.index(b"PK\x01\x02") + 6] = 0xFF  # the central directory's "version needed to extract": 25.5
    path.write_bytes(bytes(data))
    with raises_naming(path, "cannot be read as .npz", "zip file version"):
        load_events_file(path)
