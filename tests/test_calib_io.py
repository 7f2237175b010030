"""Calibration files: JSON round trips, OpenCV YAML, depth maps, events, rig configs."""

import json

import cv2
import numpy as np
import pytest

from rgbde.calib.io import (
    camera_from_json,
    load_camera,
    load_events_file,
    load_json,
    read_depth_map,
    read_opencv_yaml_camera,
    save_json,
    write_opencv_yaml,
)
from rgbde.calib.rig_config import load_rig_config
from rgbde.errors import InputError
from rgbde.geometry import CameraModel

CAM = CameraModel(640, 480, 701.3, 699.1, 306.8, 247.5, "k1k2", (-0.254, 0.1006))


def test_json_round_trip(tmp_path):
    d = {"model": "k1k2", "width": 640, "height": 480, "fx": CAM.fx, "fy": CAM.fy, "cx": CAM.cx, "cy": CAM.cy,
         "dist": list(CAM.opencv_distortion()), "rms_px": float("nan"), "arr": np.arange(3)}
    path = save_json(tmp_path / "c.json", d)
    back = load_json(path)
    assert back["rms_px"] is None and back["arr"] == [0, 1, 2]
    assert camera_from_json(back) == CAM
    assert load_camera(path) == CAM
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(InputError, match="bad.json: not valid JSON"):
        load_json(tmp_path / "bad.json")


def test_opencv_reads_our_yaml(tmp_path):
    path = write_opencv_yaml(tmp_path / "c.yaml", {"camera": CAM}, prefix_names=False, scalars={"rms_px": 0.15})
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    np.testing.assert_allclose(fs.getNode("camera_matrix").mat(), CAM.K)
    np.testing.assert_allclose(fs.getNode("distortion_coefficients").mat().ravel(), [-0.254, 0.1006, 0, 0])
    assert int(fs.getNode("image_width").real()) == 640
    fs.release()
    assert read_opencv_yaml_camera(path) == CAM
    R, t = np.eye(3), np.array([-0.12, 0.0, 0.001])
    path = write_opencv_yaml(tmp_path / "s.yaml", {"left": CAM, "right": CAM}, stereo=(R, t))
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    np.testing.assert_allclose(fs.getNode("T").mat().ravel(), t)
    np.testing.assert_allclose(fs.getNode("right_camera_matrix").mat(), CAM.K)
    fs.release()


def test_depth_maps(tmp_path):
    mm = np.array([[0, 1000], [1500, 65535]], np.uint16)
    cv2.imwrite(str(tmp_path / "d.png"), mm)
    d = read_depth_map(tmp_path / "d.png")
    assert d.dtype == np.float32
    np.testing.assert_allclose(d, [[0, 1.0], [1.5, 65.535]], rtol=1e-6)
    np.save(tmp_path / "d.npy", np.array([[0.5, np.nan]], np.float32))
    np.testing.assert_allclose(read_depth_map(tmp_path / "d.npy"), [[0.5, 0.0]])
    with pytest.raises(InputError, match="no such file"):
        read_depth_map(tmp_path / "missing.png")


def test_events_files(tmp_path):
    np.savez(tmp_path / "a.npz", x=[1, 2], y=[3, 4], t=[10, 20], p=[1, 0])
    ev = load_events_file(tmp_path / "a.npz")
    assert list(ev["p"]) == [1, -1] and list(ev["t"]) == [10, 20]
    paper = np.array([[20, 5, 6, 1], [10, 7, 8, 0]], np.float64)  # the paper's N x 4 [t_us, x, y, p]
    np.savez(tmp_path / "fevents.npz", paper)
    ev = load_events_file(tmp_path / "fevents.npz")
    assert list(ev["t"]) == [10, 20] and list(ev["x"]) == [7, 5]
    np.savez(tmp_path / "t.npz", paper.T)  # 4 x N as the authors' README says
    assert list(load_events_file(tmp_path / "t.npz")["x"]) == [7, 5]


def _config(tmp_path, text_dict):
    try:
        import yaml

        path = tmp_path / "rig.yaml"
        path.write_text(yaml.safe_dump(text_dict))
    except ImportError:
        path = tmp_path / "rig.json"
        path.write_text(json.dumps(text_dict))
    return path


def test_rig_config(tmp_path):
    cfg = {"board": {"cols": 13, "rows": 8, "square_m": 0.054}, "reference": "depth",
           "cameras": {"depth": {"images": "ir/*.png", "model": "rational"}, "rgb": "rgb/*.jpg"}}
    c = load_rig_config(_config(tmp_path, cfg))
    assert c.reference == "depth" and [k.name for k in c.cameras] == ["depth", "rgb"]
    assert c.cameras[0].images == [str(tmp_path / "ir/*.png")] and c.cameras[0].model == "rational"
    assert c.cameras[1].model == "auto" and c.pair_by == "number"
    cfg["reference"] = "event"
    with pytest.raises(InputError, match="reference.*not one of the cameras"):
        load_rig_config(_config(tmp_path, cfg))
    cfg["reference"] = "depth"
    del cfg["board"]["square_m"]
    with pytest.raises(InputError, match="lacks key 'square_m'"):
        load_rig_config(_config(tmp_path, cfg))


def test_rig_config_yaml_text(tmp_path):
    pytest.importorskip("yaml")
    path = tmp_path / "rig.yaml"
    path.write_text("board: {type: chessboard, cols: 6, rows: 4, square_m: 0.03}\n"
                    "cameras:\n  left: {images: 'l/*.jpg'}\n  right: {images: 'r/*.jpg', model: k1k2}\n")
    c = load_rig_config(path)
    assert c.reference == "left" and c.cameras[1].model == "k1k2"
    path.write_text("board: [unclosed\n")
    with pytest.raises(InputError, match="not valid YAML"):
        load_rig_config(path)


def test_one_reader_of_a_rig_files_cameras(tmp_path):
    """``rgbde calibrate --compare`` (load_rig) and ``rgbde convert`` (load_rig_file) read one cameras section."""
    from rgbde.calib.io import load_rig
    from rgbde.recordings.rig_file import load_rig_file
    from rgbde.rig import default_rig

    rig = default_rig()
    T_event_rgb = rig.T_event_rgb
    data = {"reference": "rgb", "cameras": {
        "rgb": {"camera": rig.rgb_camera.to_dict()},  # the reference: T_cam_ref is the identity
        "event": {"camera": rig.event_camera.to_dict(), "T_cam_ref": T_event_rgb.tolist()}}}
    path = tmp_path / "rig.json"
    path.write_text(json.dumps(data))
    cams, T, ref = load_rig(path)
    parsed = load_rig_file(path)
    assert ref == parsed.reference == "rgb" and set(cams) == set(parsed.cameras) == {"rgb", "event"}
    assert cams["event"] == parsed.cameras["event"] == rig.event_camera
    np.testing.assert_array_equal(T["event"], parsed.T_cam_ref["event"])
    np.testing.assert_array_equal(T["rgb"], np.eye(4))
    data["cameras"]["event"].pop("T_cam_ref")
    path.write_text(json.dumps(data))
    for read in (load_rig, load_rig_file):
        with pytest.raises(InputError, match=r"rig.json: cameras.event lacks T_cam_ref \(points of rgb -> points of event"):
            read(path)
    data["cameras"]["event"] = [1, 2]
    path.write_text(json.dumps(data))
    for read in (load_rig, load_rig_file):
        with pytest.raises(InputError, match="cameras.event must be an object"):
            read(path)
