"""Calibration targets: chessboards, ChArUco boards and circle grids, their points' object points.

- ``Chessboard(cols, rows, square_m)``: ``cols x rows`` *inner* corners, as
  OpenCV's ``patternSize`` (a board of 7 x 5 squares has 6 x 4 inner corners);
  the paper's board of 9 x 14 squares of 54 mm is ``Chessboard(13, 8, 0.054)``.
- ``CharucoBoard(squares_x, squares_y, square_m, marker_m, dictionary)``:
  OpenCV's aruco ChArUco board; a partly visible board still gives corners.
- ``CircleGrid(cols, rows, spacing_m, asymmetric=False)``: dark circles on a light
  ground, found by ``cv2.findCirclesGrid``; ``cols x rows`` is OpenCV's
  ``patternSize`` (circles per row, rows). Symmetric: centre ``(i s, j s)``.
  Asymmetric (``CALIB_CB_ASYMMETRIC_GRID``), as OpenCV's calibration sample lays it
  out: row ``j`` holds the centres ``((2 i + j % 2) s, j s)``, so rows are ``s``
  apart, circles in a row ``2 s`` apart and nearest neighbours ``sqrt(2) s``
  (OpenCV's 4x11 pattern is ``CircleGrid(4, 11, s, asymmetric=True)``).

Convention: board frame x along the board's columns, y along its rows, z into
the board (so a board facing the camera has z pointing away from it), origin
at the first inner corner (circle grids: the first circle's centre); object
points in metres.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from rgbde.errors import InputError
from rgbde.geometry import mm_from_m


_ARUCO_DICTS = (
    "DICT_4X4_50", "DICT_4X4_100", "DICT_4X4_250", "DICT_4X4_1000",
    "DICT_5X5_50", "DICT_5X5_100", "DICT_5X5_250", "DICT_5X5_1000",
    "DICT_6X6_50", "DICT_6X6_100", "DICT_6X6_250", "DICT_6X6_1000",
    "DICT_7X7_50", "DICT_7X7_100", "DICT_7X7_250", "DICT_7X7_1000",
    "DICT_ARUCO_ORIGINAL",
)


class _PointGrid:
    """What a ``cols x rows`` grid of points (chessboard corners, circle centres) has, whatever they are."""

    cols: int
    rows: int

    @property
    def n_corners(self) -> int:
        """Number of points (corners; circles of a circle grid, which calibration treats alike)."""
        return self.cols * self.rows

    @property
    def pattern_size(self) -> tuple[int, int]:
        """OpenCV's ``patternSize``: (points per row, rows)."""
        return (self.cols, self.rows)

    def _store_grid(self, *, too_small: str, min_points: int, spacing: str) -> None:
        """Check ``cols``, ``rows`` (at least 2 each and ``min_points`` in all) and ``square_m`` (> 0), and store
        them as int / float; ``too_small`` and ``spacing`` name what a refusal reports (flags ``board``, ``square``)."""
        if int(self.cols) < 2 or int(self.rows) < 2 or int(self.cols) * int(self.rows) < min_points:
            raise InputError("board", f"{too_small}, got {self.cols}x{self.rows}")
        if not float(self.square_m) > 0:
            raise InputError("square", f"{spacing} must be positive [m], got {self.square_m}")
        object.__setattr__(self, "cols", int(self.cols))
        object.__setattr__(self, "rows", int(self.rows))
        object.__setattr__(self, "square_m", float(self.square_m))

    def rotated_ids(self) -> np.ndarray:
        """Point ids after a 180 deg turn of the board (the ambiguity of symmetric boards)."""
        return np.arange(self.n_corners)[::-1].copy()


@dataclass(frozen=True)
class Chessboard(_PointGrid):
    """A chessboard: ``cols x rows`` inner corners, squares of ``square_m`` metres.

    Example:
        >>> board = Chessboard(6, 4, 0.03)
        >>> board.object_points().shape
        (24, 3)
    """

    cols: int
    rows: int
    square_m: float

    def __post_init__(self):
        self._store_grid(too_small="a chessboard needs at least 2x2 inner corners", min_points=4, spacing="square size")

    @property
    def symmetric(self) -> bool:
        """True when a 180 deg turn of the board gives the same grid (both counts even
        or both odd): the corner order is then ambiguous between two cameras."""
        return (self.cols % 2) == (self.rows % 2)

    def object_points(self) -> np.ndarray:
        """(cols * rows, 3) corners in the board frame [m], row-major as OpenCV orders them."""
        jj, ii = np.meshgrid(np.arange(self.rows), np.arange(self.cols), indexing="ij")
        pts = np.zeros((self.n_corners, 3))
        pts[:, 0] = ii.ravel() * self.square_m
        pts[:, 1] = jj.ravel() * self.square_m
        return pts

    def describe(self) -> str:
        return f"chessboard {self.cols}x{self.rows} inner corners, {mm_from_m(self.square_m):g} mm squares"

    def to_dict(self) -> dict:
        return {"type": "chessboard", "cols": self.cols, "rows": self.rows, "square_m": self.square_m}


@dataclass(frozen=True)
class CharucoBoard:
    """OpenCV's ChArUco board: ``squares_x x squares_y`` squares, markers inside the white ones.

    Corner ids are OpenCV's (``(squares_x - 1) * (squares_y - 1)`` inner corners).
    """

    squares_x: int
    squares_y: int
    square_m: float
    marker_m: float
    dictionary: str = "DICT_4X4_50"

    def __post_init__(self):
        if int(self.squares_x) < 3 or int(self.squares_y) < 3:
            raise InputError("board", f"a ChArUco board needs at least 3x3 squares, got {self.squares_x}x{self.squares_y}")
        if not (0 < float(self.marker_m) < float(self.square_m)):
            raise InputError("marker", f"marker size must be in (0, square size), got {self.marker_m} for {self.square_m}")
        if self.dictionary not in _ARUCO_DICTS:
            raise InputError("dictionary", f"unknown ArUco dictionary {self.dictionary!r}; expected one of {list(_ARUCO_DICTS)}")
        object.__setattr__(self, "squares_x", int(self.squares_x))
        object.__setattr__(self, "squares_y", int(self.squares_y))
        object.__setattr__(self, "square_m", float(self.square_m))
        object.__setattr__(self, "marker_m", float(self.marker_m))

    @property
    def n_corners(self) -> int:
        return (self.squares_x - 1) * (self.squares_y - 1)

    symmetric = False  # markers make the corner ids unambiguous

    def cv_board(self):
        """The ``cv2.aruco.CharucoBoard`` of this target."""
        import cv2

        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard((self.squares_x, self.squares_y), self.square_m, self.marker_m, dictionary)

    def object_points(self) -> np.ndarray:
        """(n_corners, 3) inner corners in the board frame [m], indexed by ChArUco id."""
        return np.asarray(self.cv_board().getChessboardCorners(), dtype=np.float64).reshape(-1, 3)

    def describe(self) -> str:
        return (f"ChArUco {self.squares_x}x{self.squares_y} squares of {mm_from_m(self.square_m):g} mm, "
                f"markers {mm_from_m(self.marker_m):g} mm ({self.dictionary})")

    def to_dict(self) -> dict:
        return {"type": "charuco", "squares_x": self.squares_x, "squares_y": self.squares_y,
                "square_m": self.square_m, "marker_m": self.marker_m, "dictionary": self.dictionary}


#: The values of ``--target`` and the board ``type`` of a rig config, besides ``charuco``.
TARGET_KINDS = ("chessboard", "circles", "acircles")


@dataclass(frozen=True)
class CircleGrid(_PointGrid):
    """A grid of dark circles: ``cols x rows`` circles (OpenCV's ``patternSize``), centres ``spacing_m`` apart.

    ``asymmetric``: OpenCV's asymmetric grid (see the module docstring: rows ``s``
    apart, every other row shifted by ``s``, circles ``2 s`` apart in a row).
    ``radius_m``: the circles' radius (what the simulator draws; detection does not
    need it); default a quarter of the nearest-neighbour distance.

    Example:
        >>> grid = CircleGrid(4, 11, 0.02, asymmetric=True)
        >>> grid.object_points()[:5, :2].round(3).tolist()
        [[0.0, 0.0], [0.04, 0.0], [0.08, 0.0], [0.12, 0.0], [0.02, 0.02]]
    """

    cols: int
    rows: int
    square_m: float
    asymmetric: bool = False
    radius_m: float | None = None

    def __post_init__(self):
        self._store_grid(too_small="a circle grid needs at least 2x2 circles and 6 in all", min_points=6,
                         spacing="circle spacing")
        object.__setattr__(self, "asymmetric", bool(self.asymmetric))
        r = 0.25 * self.nearest_m if self.radius_m is None else float(self.radius_m)
        if not 0 < r < 0.5 * self.nearest_m:
            raise InputError("radius", f"circle radius must be in (0, {0.5 * self.nearest_m:g}) m "
                                       f"(half the nearest centre distance), got {r}")
        object.__setattr__(self, "radius_m", r)

    @property
    def kind(self) -> str:
        """``"acircles"`` or ``"circles"``: the ``--target`` value of this grid."""
        return "acircles" if self.asymmetric else "circles"

    @property
    def nearest_m(self) -> float:
        """The distance between neighbouring centres [m]: ``s``, or ``sqrt(2) s`` for the asymmetric grid."""
        return float(np.sqrt(2.0) * self.square_m) if self.asymmetric else self.square_m

    @property
    def symmetric(self) -> bool:
        """True when a 180 deg turn gives the same grid (symmetric grids; asymmetric ones with an even row count)."""
        return (not self.asymmetric) or self.rows % 2 == 0

    def object_points(self) -> np.ndarray:
        """(cols * rows, 3) circle centres in the board frame [m], row by row as ``cv2.findCirclesGrid`` orders them."""
        j, i = np.divmod(np.arange(self.n_corners), self.cols)
        pts = np.zeros((self.n_corners, 3))
        pts[:, 0] = ((2 * i + j % 2) if self.asymmetric else i) * self.square_m
        pts[:, 1] = j * self.square_m
        return pts

    def extent(self) -> tuple[float, float, float, float]:
        """(x0, y0, x1, y1) [m] of the printed area: the centres' box grown by one nearest distance."""
        pts = self.object_points()
        m = self.nearest_m
        return (-m, -m, float(pts[:, 0].max()) + m, float(pts[:, 1].max()) + m)

    def describe(self) -> str:
        what = "asymmetric circle grid" if self.asymmetric else "circle grid"
        return (f"{what} {self.cols}x{self.rows} circles, {mm_from_m(self.square_m):g} mm spacing, "
                f"{mm_from_m(self.radius_m):g} mm radius")

    def to_dict(self) -> dict:
        return {"type": self.kind, "cols": self.cols, "rows": self.rows, "square_m": self.square_m,
                "radius_m": self.radius_m}


Target = Chessboard | CharucoBoard | CircleGrid


def parse_board(text: str, square_m: float, *, marker_m: float | None = None,
                dictionary: str = "DICT_4X4_50", kind: str = "chessboard") -> Target:
    """``"6x4"`` -> ``Chessboard(6, 4, square_m)`` (inner corners); with ``marker_m``
    -> ``CharucoBoard`` of ``6x4`` *squares*; ``kind="circles"`` or ``"acircles"``
    -> ``CircleGrid`` of ``6x4`` circles, centres ``square_m`` apart (``--target``)."""
    if kind not in TARGET_KINDS:
        raise InputError("--target", f"must be one of {', '.join(TARGET_KINDS)}, got {kind!r}")
    m = re.fullmatch(r"\s*(\d+)\s*[xX*,]\s*(\d+)\s*", str(text))
    if not m:
        what = "inner corners" if kind == "chessboard" else "circles per row x rows"
        raise InputError("--board", f"expected COLSxROWS (e.g. 6x4 {what}), got {text!r}")
    a, b = int(m.group(1)), int(m.group(2))
    if kind != "chessboard":
        if marker_m is not None:
            raise InputError("--marker", f"ChArUco markers go with --target chessboard, not {kind}")
        try:
            return CircleGrid(a, b, square_m, asymmetric=kind == "acircles")
        except InputError as exc:
            raise InputError("--board", exc.problem) from None
    if marker_m is None:
        return Chessboard(a, b, square_m)
    return CharucoBoard(a, b, square_m, marker_m, dictionary)


def target_from_dict(d: dict, *, where: str = "board") -> Target:
    """Inverse of ``Target.to_dict`` (the ``board:`` section of a rig config)."""
    try:
        kind = str(d.get("type", "chessboard")).lower()
        if kind == "chessboard":
            return Chessboard(int(d["cols"]), int(d["rows"]), float(d["square_m"]))
        if kind == "charuco":
            return CharucoBoard(int(d["squares_x"]), int(d["squares_y"]), float(d["square_m"]),
                                float(d["marker_m"]), str(d.get("dictionary", "DICT_4X4_50")))
        if kind in ("circles", "acircles"):
            radius = d.get("radius_m")
            return CircleGrid(int(d["cols"]), int(d["rows"]), float(d["square_m"]), asymmetric=kind == "acircles",
                              radius_m=None if radius is None else float(radius))
    except KeyError as exc:
        raise InputError(where, f"board description lacks key {exc.args[0]!r}") from None
    except (TypeError, ValueError) as exc:
        raise InputError(where, f"bad board description: {exc}") from None
    raise InputError(where, f"unknown board type {kind!r}; expected 'chessboard', 'charuco', 'circles' or 'acircles'")


__all__ = [
    "TARGET_KINDS",
    "CharucoBoard",
    "Chessboard",
    "CircleGrid",
    "Target",
    "parse_board",
    "target_from_dict",
]
