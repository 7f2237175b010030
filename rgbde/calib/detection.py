"""Board detection, one result per image: a ``Detection``, detected or rejected with a reason.

Reasons (``REJECT_REASONS``): ``"not found"``, ``"partial"``, ``"blurred"``,
``"board size mismatch"``; nothing is dropped silently. A detected view's
``Observation`` (corners and object points) is what calibration consumes.
Corners are refined by ``rgbde.calib.corners``; blur is measured by
``rgbde.calib.blur``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rgbde.calib.blur import edge_blur_px, edge_blur_px_charuco
from rgbde.calib.boards import CharucoBoard, Chessboard, CircleGrid, Target
from rgbde.calib.corners import as_points, nearest_spacing, refine_circle_centres, refine_corners
from rgbde.calib.images import read_image, to_gray8
from rgbde.errors import InputError


#: Reasons a view is rejected, as written in ``Detection.reason``.
REJECT_REASONS = ("not found", "partial", "blurred", "board size mismatch")


@dataclass(frozen=True)
class Observation:
    """Corners of one target in one image: what calibration consumes.

    ``object_points`` (N, 3) [m] in the board frame, ``image_points`` (N, 2) [px],
    ``ids`` (N,) corner ids of the target, ``image_size`` (width, height).
    """

    name: str
    image_size: tuple[int, int]
    object_points: np.ndarray
    image_points: np.ndarray
    ids: np.ndarray

    def __post_init__(self):
        obj = np.asarray(self.object_points, dtype=np.float64).reshape(-1, 3)
        img = np.asarray(self.image_points, dtype=np.float64).reshape(-1, 2)
        ids = np.asarray(self.ids, dtype=np.int64).ravel()
        if not (len(obj) == len(img) == len(ids)):
            raise InputError(self.name, f"{len(obj)} object points, {len(img)} image points, {len(ids)} ids")
        for a in (obj, img, ids):
            a.setflags(write=False)
        object.__setattr__(self, "object_points", obj)
        object.__setattr__(self, "image_points", img)
        object.__setattr__(self, "ids", ids)
        object.__setattr__(self, "image_size", (int(self.image_size[0]), int(self.image_size[1])))

    @property
    def n(self) -> int:
        return len(self.ids)

    def subset(self, mask: np.ndarray) -> "Observation":
        return Observation(self.name, self.image_size, self.object_points[mask], self.image_points[mask], self.ids[mask])

    def with_ids(self, ids: np.ndarray, object_points: np.ndarray) -> "Observation":
        """The same image points relabelled (used to undo a 180 deg board ambiguity)."""
        return Observation(self.name, self.image_size, object_points, self.image_points, ids)


@dataclass(frozen=True)
class Detection:
    """Detection result of one image: ``ok`` with corners, or rejected with ``reason``.

    ``corners`` (N, 2) [px] and ``ids`` (N,) are set when the target was found
    (even when rejected as blurred); ``blur_px`` is the estimated edge blur
    (Gaussian sigma, pixels) measured across the board's edges; ``detail`` says
    more for people (e.g. the board size that was found instead).
    """

    path: str
    image_size: tuple[int, int]
    ok: bool
    reason: str | None = None
    detail: str = ""
    corners: np.ndarray | None = None
    ids: np.ndarray | None = None
    blur_px: float | None = None
    found_size: tuple[int, int] | None = None

    @property
    def name(self) -> str:
        return Path(self.path).name

    def describe(self) -> str:
        if self.ok:
            blur = f", edge blur {self.blur_px:.2f} px" if self.blur_px is not None else ""
            return f"{self.name}: {len(self.ids)} corners{blur}"
        return f"{self.name}: {self.reason}" + (f" ({self.detail})" if self.detail else "")

    def observation(self, target: Target) -> Observation:
        if not self.ok:
            raise InputError(self.path, f"no usable corners: {self.reason}")
        obj = target.object_points()[self.ids]
        return Observation(self.path, self.image_size, obj, self.corners, self.ids)

    def to_dict(self) -> dict:
        d = {"path": self.path, "ok": self.ok, "reason": self.reason, "detail": self.detail,
             "n_corners": 0 if self.ids is None else int(len(self.ids)), "blur_px": self.blur_px}
        if self.found_size is not None:
            d["found_size"] = list(self.found_size)
        return d


@dataclass(frozen=True)
class DetectOptions:
    """Options of ``detect``.

    ``refine``: ``"saddle"`` (default; cornerSubPix then a saddle-point fit) or
    ``"cornersubpix"`` (plain OpenCV). ``max_blur_px``: reject views whose edges
    are blurred more than this (Gaussian sigma in pixels); ``None`` keeps all.
    ``min_corners``: fewest ChArUco corners for a usable partial view.
    """

    refine: str = "saddle"
    max_blur_px: float | None = 3.0
    min_corners: int = 8
    probe_size: bool = True

    def __post_init__(self):
        if self.refine not in ("saddle", "cornersubpix"):
            raise InputError("refine", f"expected 'saddle' or 'cornersubpix', got {self.refine!r}")


def detect(image: np.ndarray, target: Target, *, path: str = "<image>",
           options: DetectOptions = DetectOptions()) -> Detection:
    """Find ``target`` in one image; never raises for a target that is not there.

    Returns a ``Detection``: ``ok`` with refined corners (N, 2) [px] and ids, or
    rejected with ``reason`` in ``REJECT_REASONS``.
    """
    gray = to_gray8(image)
    size = (gray.shape[1], gray.shape[0])
    if isinstance(target, CharucoBoard):
        return _detect_charuco(gray, target, path, size, options)
    if isinstance(target, CircleGrid):
        return _detect_circles(gray, target, path, size, options)
    return _detect_chessboard(gray, target, path, size, options)


def detect_files(paths: list[str], target: Target, *, options: DetectOptions = DetectOptions(),
                 check_same_size: bool = True) -> list[Detection]:
    """Detect ``target`` in every file; unreadable files and mixed image sizes raise ``InputError``."""
    if not paths:
        raise InputError("images", "no image given")
    detections = []
    first: tuple[str, tuple[int, int]] | None = None
    for p in paths:
        image = read_image(p)
        size = (image.shape[1], image.shape[0])
        if check_same_size:
            if first is None:
                first = (p, size)
            elif size != first[1]:
                raise InputError(p, f"image size {size[0]}x{size[1]} differs from {Path(first[0]).name}'s "
                                    f"{first[1][0]}x{first[1][1]}: one calibration takes the images of one camera mode")
        detections.append(detect(image, target, path=p, options=options))
    return detections


def _detect_chessboard(gray, target: Chessboard, path, size, options) -> Detection:
    import cv2

    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    found, corners = cv2.findChessboardCorners(gray, target.pattern_size, flags=flags)
    pts = as_points(corners) if found else None
    probe = _probe_grid(gray) if options.probe_size else None
    if probe is not None:
        (fc, fr), probe_pts, cut_off = probe
        larger = fc * fr > target.n_corners
        if larger:  # the detectors also find a part of a larger board: refuse it
            return Detection(path, size, False, "board size mismatch",
                             f"found a {fc}x{fr} inner-corner grid, expected {target.cols}x{target.rows}",
                             found_size=(fc, fr))
        if pts is None and (fc, fr) == (target.cols, target.rows):
            pts = probe_pts
        elif pts is None and (fc, fr) == (target.rows, target.cols):
            pts = probe_pts.reshape(fr, fc, 2).transpose(1, 0, 2).reshape(-1, 2)
    if pts is None:
        return _why_not_found(gray, target, path, size, probe)
    if len(pts) != target.n_corners:
        return Detection(path, size, False, "partial", f"{len(pts)} of {target.n_corners} corners")
    pts = refine_corners(gray, pts, method=options.refine)
    ids = np.arange(target.n_corners)
    blur = edge_blur_px(gray, pts, (target.cols, target.rows))
    if options.max_blur_px is not None and blur > options.max_blur_px:
        return Detection(path, size, False, "blurred", f"edge blur {blur:.2f} px > {options.max_blur_px:g} px",
                         pts, ids, blur)
    return Detection(path, size, True, None, "", pts, ids, blur)


def _probe_grid(gray):
    """The whole chessboard grid in the image, whatever its size, by OpenCV's
    sector-based detector: ``((cols, rows), corners (N, 2) [px], cut_off)`` or ``None``.

    ``cut_off`` is True when the grid reaches within 1.5 corner spacings of
    the image border (so the board may go on outside the image).
    """
    import cv2

    probe = gray
    scale = 1.0
    if max(gray.shape) > 1400:  # the probe needs no full resolution
        scale = 1400.0 / max(gray.shape)
        probe = cv2.resize(gray, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    try:
        ok, found, meta = cv2.findChessboardCornersSBWithMeta(probe, (3, 3), cv2.CALIB_CB_LARGER)
    except cv2.error:
        return None
    if not ok or meta is None or found is None:
        return None
    rows, cols = int(meta.shape[0]), int(meta.shape[1])  # meta is (rows, cols) of the grid, in corners
    pts = (as_points(found) + 0.5) / scale - 0.5
    if len(pts) != rows * cols:
        return None
    h, w = gray.shape[:2]
    spacing = float(np.median(nearest_spacing(pts)))
    margin = min(pts[:, 0].min(), pts[:, 1].min(), w - 1 - pts[:, 0].max(), h - 1 - pts[:, 1].max())
    return (cols, rows), pts, bool(margin < 1.5 * spacing)


def _why_not_found(gray, target: Chessboard, path, size, probe) -> Detection:
    """Tell a partial board, a board of another size and a blurred image apart."""
    import cv2

    if probe is not None:
        (fc, fr), _, cut_off = probe
        fits = (fc <= target.cols and fr <= target.rows) or (fc <= target.rows and fr <= target.cols)
        if fits and cut_off:
            return Detection(path, size, False, "partial",
                             f"only a {fc}x{fr} part of the {target.cols}x{target.rows} board is visible",
                             found_size=(fc, fr))
        return Detection(path, size, False, "board size mismatch",
                         f"found a {fc}x{fr} inner-corner grid, expected {target.cols}x{target.rows}",
                         found_size=(fc, fr))
    sharp = float(cv2.Laplacian(gray, cv2.CV_64F).var())
    if sharp < 5.0:
        return Detection(path, size, False, "blurred", f"image has almost no sharp edges (Laplacian variance {sharp:.1f})")
    return Detection(path, size, False, "not found", f"no {target.cols}x{target.rows} chessboard")


def _detect_charuco(gray, target: CharucoBoard, path, size, options) -> Detection:
    import cv2

    detector = cv2.aruco.CharucoDetector(target.cv_board())
    ch_corners, ch_ids, marker_corners, marker_ids = detector.detectBoard(gray)
    n = 0 if ch_ids is None else int(np.asarray(ch_ids).size)
    if n == 0:
        nm = 0 if marker_ids is None else int(np.asarray(marker_ids).size)
        if nm:
            return Detection(path, size, False, "partial", f"{nm} markers but no ChArUco corner")
        sharp = float(cv2.Laplacian(gray, cv2.CV_64F).var())
        if sharp < 5.0:
            return Detection(path, size, False, "blurred", f"image has almost no sharp edges (Laplacian variance {sharp:.1f})")
        return Detection(path, size, False, "not found", "no ArUco marker of the board")
    pts = as_points(ch_corners)
    ids = np.asarray(ch_ids, dtype=np.int64).ravel()
    if n < options.min_corners or _collinear(target.object_points()[ids]):
        return Detection(path, size, False, "partial", f"{n} of {target.n_corners} corners (need {options.min_corners}, not on one line)",
                         pts, ids)
    pts = refine_corners(gray, pts, method=options.refine)
    blur = edge_blur_px_charuco(gray, pts, ids, target)
    if options.max_blur_px is not None and blur is not None and blur > options.max_blur_px:
        return Detection(path, size, False, "blurred", f"edge blur {blur:.2f} px > {options.max_blur_px:g} px", pts, ids, blur)
    detail = "" if n == target.n_corners else f"partial board: {n} of {target.n_corners} corners"
    return Detection(path, size, True, None, detail, pts, ids, blur)


def circle_blob_detector(image_size: tuple[int, int]):
    """``cv2.SimpleBlobDetector`` for dark circles in board images made from frames or from events.

    ``image_size`` (W, H). Reasons, against OpenCV's defaults:

    - ``minArea`` 8 px (default 25): a DAVIS346 (346 x 260) sees a 20 mm circle at
      0.5 m as an 11 px disc, and an event image's circles as small; 8 px keeps
      discs of about 3 px across. ``maxArea`` 2 % of the image (default 5000 px):
      a near circle in a 4K frame is larger than 5000 px, and the screen's dark
      surround in an event image (no events: black) is not a circle at any size.
    - Thresholds 20-230 in steps of 10, ``minRepeatability`` 3: an event image has
      grainy grey levels (a count of events per pixel), so a blob must persist over
      three thresholds; a one-threshold speck of noise does not.
    - ``minCircularity`` 0.5 (default 0.8) and ``minInertiaRatio`` 0.15 (default
      0.1): a circle tilted by 60 deg images as an ellipse of axis ratio 0.5
      (circularity about 0.85 before pixelation), small pixelated blobs lose more;
      0.15 still refuses streaks.
    - ``minConvexity`` 0.8 (default 0.95): the grain of an event image frays the
      small blobs' contours.
    - ``minDistBetweenBlobs`` 2 px (default 10): neighbours in a small, far grid are
      closer than 10 px, and the grid finder orders the points anyway.
    """
    import cv2

    w, h = image_size
    p = cv2.SimpleBlobDetector_Params()
    p.blobColor = 0
    p.minThreshold, p.maxThreshold, p.thresholdStep = 20.0, 230.0, 10.0
    p.minRepeatability = 3
    p.minDistBetweenBlobs = 2.0
    p.filterByArea, p.minArea, p.maxArea = True, 8.0, max(100.0, 0.02 * w * h)
    p.filterByCircularity, p.minCircularity = True, 0.5
    p.filterByInertia, p.minInertiaRatio = True, 0.15
    p.filterByConvexity, p.minConvexity = True, 0.8
    return cv2.SimpleBlobDetector_create(p)


def _find_grid(gray, pattern_size, asymmetric: bool, detector):
    import cv2

    flags = cv2.CALIB_CB_ASYMMETRIC_GRID if asymmetric else cv2.CALIB_CB_SYMMETRIC_GRID
    # OpenCV's grid finder first; its clustering variant (a hierarchical clustering of the blobs and the
    # grid's convex hull) where that fails: it finds grids under stronger perspective (a board tilted ~45 deg)
    for extra in (0, cv2.CALIB_CB_CLUSTERING):
        try:
            found, centres = cv2.findCirclesGrid(gray, pattern_size, flags=flags | extra, blobDetector=detector)
        except cv2.error:
            continue
        if found and centres is not None:
            pts = as_points(centres)
            if len(pts) == pattern_size[0] * pattern_size[1]:
                return pts
    return None


def _detect_circles(gray, target: CircleGrid, path, size, options) -> Detection:
    import cv2

    # a light Gaussian (0.7 px) before the blob detector only: it joins the grain of an event image into
    # blobs; the centres are refined on the image itself
    smooth = cv2.GaussianBlur(gray, (0, 0), 0.7)
    detector = circle_blob_detector(size)
    keypoints = detector.detect(smooth)
    pts = _find_grid(smooth, target.pattern_size, target.asymmetric, detector)
    n_blobs = len(keypoints)
    if options.probe_size and (pts is None or n_blobs > target.n_corners):
        # another grid size among the blobs? (a larger grid also holds the expected one)
        other = _probe_circle_grid(smooth, n_blobs, target, detector)
        if other is not None:
            return Detection(path, size, False, "board size mismatch",
                             f"found a {other[0]}x{other[1]} {_kind_text(target)}, expected {target.cols}x{target.rows}",
                             found_size=other)
    if pts is None:
        sharp = float(cv2.Laplacian(gray, cv2.CV_64F).var())
        if sharp < 5.0:
            return Detection(path, size, False, "blurred",
                             f"image has almost no sharp edges (Laplacian variance {sharp:.1f})")
        if target.n_corners // 2 <= n_blobs < target.n_corners:  # most of the grid, some circles missing
            return Detection(path, size, False, "partial",
                             f"{n_blobs} circle-like blobs, a {target.cols}x{target.rows} {_kind_text(target)} has "
                             f"{target.n_corners}")
        return Detection(path, size, False, "not found",
                         f"no {target.cols}x{target.rows} {_kind_text(target)} ({n_blobs} circle-like blobs)")
    kp_xy = np.array([k.pt for k in keypoints], np.float64).reshape(-1, 2)
    kp_size = np.array([k.size for k in keypoints], np.float64)
    nearest = np.argmin(np.linalg.norm(pts[:, None, :] - kp_xy[None, :, :], axis=-1), axis=1)
    pts = refine_circle_centres(gray, pts, kp_size[nearest])
    return Detection(path, size, True, None, "", pts, np.arange(target.n_corners), None)


def _probe_circle_grid(gray, n_blobs: int, target: CircleGrid, detector) -> tuple[int, int] | None:
    """The size (cols, rows) of a circle grid of another size made of all ``n_blobs`` blobs, or ``None``."""
    if n_blobs < 6 or n_blobs > 400:
        return None
    for a in range(2, n_blobs // 2 + 1):
        if n_blobs % a or (a, n_blobs // a) == target.pattern_size:
            continue
        if _find_grid(gray, (a, n_blobs // a), target.asymmetric, detector) is not None:
            return (a, n_blobs // a)
    return None


def _kind_text(target: CircleGrid) -> str:
    return "asymmetric circle grid" if target.asymmetric else "circle grid"


def _collinear(obj: np.ndarray) -> bool:
    if len(obj) < 3:
        return True
    c = obj[:, :2] - obj[:, :2].mean(0)
    s = np.linalg.svd(c, compute_uv=False)
    return bool(s[1] < 1e-6 * max(s[0], 1e-12))


def usable(detections: list[Detection], target: Target, *, min_views: int, what: str = "images") -> list[Observation]:
    """Observations of the usable detections; ``InputError`` listing every rejection
    when fewer than ``min_views`` are usable (or when the board size is wrong)."""
    good = [d for d in detections if d.ok]
    if len(good) >= min_views:
        return [d.observation(target) for d in good]
    mismatched = [d for d in detections if d.reason == "board size mismatch"]
    if not good and mismatched and isinstance(target, CircleGrid):
        sizes = sorted({tuple(d.found_size) for d in mismatched if d.found_size})
        found = ", ".join(f"{c}x{r}" for c, r in sizes)
        raise InputError(
            "--board",
            f"no image shows a {_target_size_text(target)}; {len(mismatched)} of {len(detections)} {what} show a "
            f"{found} {_kind_text(target)} instead (e.g. {mismatched[0].path}). --board counts circles per row "
            f"x rows (OpenCV's patternSize).",
        )
    if not good and mismatched:
        wide = target.cols >= target.rows if isinstance(target, Chessboard) else True
        sizes = sorted({(max(d.found_size), min(d.found_size)) if wide else (min(d.found_size), max(d.found_size))
                        for d in mismatched if d.found_size})
        found = ", ".join(f"{c}x{r}" for c, r in sizes)
        raise InputError(
            "--board",
            f"no image shows a {_target_size_text(target)} board; {len(mismatched)} of {len(detections)} {what} show a "
            f"{found} inner-corner grid instead. --board counts inner corners (squares - 1) per row and per column.",
        )
    rejected = "; ".join(d.describe() for d in detections if not d.ok)
    raise InputError(
        what,
        f"only {len(good)} of {len(detections)} {what} are usable, need at least {min_views}. Rejected: {rejected}",
    )


def _target_size_text(target: Target) -> str:
    if isinstance(target, Chessboard):
        return f"{target.cols}x{target.rows} inner-corner"
    if isinstance(target, CircleGrid):
        return f"{target.cols}x{target.rows} {_kind_text(target)}"
    return f"{target.squares_x}x{target.squares_y}-square ChArUco"


__all__ = [
    "circle_blob_detector",
    "DetectOptions",
    "Detection",
    "Observation",
    "REJECT_REASONS",
    "detect",
    "detect_files",
    "usable",
]
