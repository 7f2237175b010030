"""Target detection: per-image results, rejection reasons, bad input."""

import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from rgbde.calib.synthetic import make_synthetic_rig, render_board_image
from rgbde.calib.targets import (
    CharucoBoard,
    Chessboard,
    DetectOptions,
    as_points,
    detect,
    detect_files,
    expand_images,
    parse_board,
    to_gray8,
    usable,
)
from rgbde.errors import InputError
from rgbde.geometry import CameraModel, transform_points

SONY = Path(__file__).parent / "data" / "calib" / "boofcv_sony_hx5v_chess"
BOARD = Chessboard(6, 4, 0.03)


def test_corners_of_opencv_4_and_5_shapes():
    pts = np.arange(48, dtype=np.float32).reshape(24, 2)
    np.testing.assert_array_equal(as_points(pts), pts)  # OpenCV 5: (N, 2)
    np.testing.assert_array_equal(as_points(pts.reshape(24, 1, 2)), pts)  # OpenCV 4.x: (N, 1, 2)
    assert as_points(None).shape == (0, 2)


def test_object_points_follow_opencv_order():
    b = Chessboard(3, 2, 0.05)
    np.testing.assert_allclose(b.object_points()[:4], [[0, 0, 0], [0.05, 0, 0], [0.1, 0, 0], [0, 0.05, 0]])
    assert parse_board("6x4", 0.03) == BOARD
    assert isinstance(parse_board("5x7", 0.04, marker_m=0.03), CharucoBoard)
    with pytest.raises(InputError, match="COLSxROWS"):
        parse_board("six by four", 0.03)
    with pytest.raises(InputError, match="positive"):
        Chessboard(6, 4, -0.03)


def test_sony_images_all_detected():
    dets = detect_files(expand_images(str(SONY / "*.jpg")), BOARD)
    assert len(dets) == 13 and all(d.ok for d in dets)
    for d in dets:
        assert d.corners.shape == (24, 2) and d.image_size == (640, 480)
        assert 0.5 < d.blur_px < 1.5


@pytest.fixture(scope="module")
def small_view():
    """A 320x240 camera looking at a 6x4 board, with its true corner positions."""
    cam = CameraModel(320, 240, 300.0, 300.0, 160.3, 119.7, "k1k2", (-0.2, 0.05))
    rig = make_synthetic_rig(n_views=1, noise_px=0.0, seed=5, cameras={"depth": cam}, target=BOARD,
                             distance_m=(0.25, 0.3), max_tilt_deg=30)
    T = rig.T_depth_board[0]
    truth = cam.project(transform_points(T, BOARD.object_points()))
    return cam, T, truth


def test_saddle_refinement_beats_cornersubpix(small_view):
    cam, T, truth = small_view
    img = render_board_image(cam, T, BOARD, noise=1.0, seed=1)
    errs = {}
    for refine in ("cornersubpix", "saddle"):
        d = detect(img, BOARD, options=DetectOptions(refine=refine))
        assert d.ok
        # OpenCV may order the corners from either end of the board
        e = min((np.linalg.norm(d.corners - truth, axis=1), np.linalg.norm(d.corners[::-1] - truth, axis=1)),
                key=lambda x: x.mean())
        errs[refine] = float(np.sqrt(np.mean(e ** 2)))
    assert errs["saddle"] < 0.08
    assert errs["saddle"] < errs["cornersubpix"]


def test_rejection_reasons(small_view):
    cam, T, _ = small_view
    img = render_board_image(cam, T, BOARD)
    assert detect(img, BOARD).ok
    blurred = detect(render_board_image(cam, T, BOARD, blur_px=4.0), BOARD)
    assert not blurred.ok and blurred.reason == "blurred"
    # the board's right part cut off by the image border
    xs = np.sort(detect(img, BOARD).corners[:, 0])
    cut = np.ascontiguousarray(img[:, : int((xs[15] + xs[16]) / 2) + 3])  # 4 of 6 corner columns left
    partial = detect(cut, BOARD)
    assert not partial.ok and partial.reason == "partial", partial.describe()
    assert detect(np.full((240, 320), 110, np.uint8), BOARD).reason in ("not found", "blurred")
    mismatch = detect(img, Chessboard(5, 4, 0.03))
    assert not mismatch.ok and mismatch.reason == "board size mismatch" and mismatch.found_size == (6, 4)


def test_charuco_detection():
    board = CharucoBoard(5, 7, 0.04, 0.03, "DICT_4X4_50")
    img = board.cv_board().generateImage((500, 700), marginSize=40)
    H = np.array([[0.8, 0.1, 60.0], [-0.05, 0.85, 40.0], [0.0001, 0.0002, 1.0]])
    warped = cv2.warpPerspective(img, H, (640, 760), borderValue=255)
    d = detect(warped, board)
    assert d.ok and len(d.ids) == board.n_corners
    obs = d.observation(board)
    assert obs.object_points.shape == (board.n_corners, 3)
    # partial: half the board hidden still gives a usable view of the visible corners
    hidden = warped.copy()
    hidden[:, 330:] = 255
    dp = detect(hidden, board)
    assert dp.ok and 8 <= len(dp.ids) < board.n_corners and "partial" in dp.detail


def test_ir_16_bit_is_normalised():
    ir = (np.arange(100, dtype=np.uint16).reshape(10, 10) * 40)
    g = to_gray8(ir)
    assert g.dtype == np.uint8 and g.max() == 255


# ---------------------------------------------------------------- bad input


def _copy_sony(tmp_path, n):
    for f in sorted(SONY.glob("*.jpg"))[:n]:
        shutil.copy(f, tmp_path / f.name)


def test_too_few_usable_views_names_the_rejections(tmp_path, small_view):
    cam, T, _ = small_view
    _copy_sony(tmp_path, 2)
    dets = detect_files(expand_images(str(tmp_path / "*.jpg")), BOARD)
    with pytest.raises(InputError, match=r"only 2 of 2 images are usable, need at least 4"):
        usable(dets, BOARD, min_views=4)
    blank = tmp_path / "frame99.jpg"
    cv2.imwrite(str(blank), np.full((480, 640), 128, np.uint8))
    dets = detect_files(expand_images(str(tmp_path / "*.jpg")), BOARD)
    with pytest.raises(InputError, match=r"frame99.jpg: (not found|blurred)"):
        usable(dets, BOARD, min_views=4)


def test_wrong_board_size_is_explained(tmp_path):
    _copy_sony(tmp_path, 3)
    dets = detect_files(expand_images(str(tmp_path / "*.jpg")), Chessboard(7, 5, 0.03))
    assert all(d.reason == "board size mismatch" for d in dets)
    with pytest.raises(InputError, match=r"--board: no image shows a 7x5 inner-corner board.*6x4.*inner corners"):
        usable(dets, Chessboard(7, 5, 0.03), min_views=2)


def test_mixed_image_sizes_name_the_file(tmp_path):
    _copy_sony(tmp_path, 3)
    small = cv2.resize(cv2.imread(str(SONY / "frame04.jpg")), (320, 240))
    cv2.imwrite(str(tmp_path / "frame04.jpg"), small)
    with pytest.raises(InputError, match=r"frame04.jpg: image size 320x240 differs from frame01.jpg's 640x480"):
        detect_files(expand_images(str(tmp_path / "*.jpg")), BOARD)


def test_unreadable_file_names_the_file(tmp_path):
    _copy_sony(tmp_path, 2)
    (tmp_path / "frame03.jpg").write_bytes(b"not a jpeg at all")
    with pytest.raises(InputError, match=r"frame03.jpg: cannot be read as an image"):
        detect_files(expand_images(str(tmp_path / "*.jpg")), BOARD)
    with pytest.raises(InputError, match="matches no file"):
        expand_images(str(tmp_path / "*.png"))


def test_detection_does_not_modify_the_image(small_view):
    cam, T, _ = small_view
    img = render_board_image(cam, T, BOARD)
    before = img.copy()
    detect(img, BOARD)
    np.testing.assert_array_equal(img, before)
