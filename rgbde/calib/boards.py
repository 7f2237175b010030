"""Calibration targets: chessboards and ChArUco boards, their corners' object points.

- ``Chessboard(cols, rows, square_m)``: ``cols x rows`` *inner* corners, as
  OpenCV's ``patternSize`` (a board of 7 x 5 squares has 6 x 4 inner corners);
  the paper's board of 9 x 14 squares of 54 mm is ``Chessboard(13, 8, 0.054)``.
- ``CharucoBoard(squares_x, squares_y, square_m, marker_m, dictionary)``:
  OpenCV's aruco ChArUco board; a partly visible board still gives corners.

Convention: board frame x along the board's columns, y along its rows, z into
the board (so a board facing the camera has z pointing away from it), origin
at the first inner corner; object points in metres.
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


@dataclass(frozen=True)
class Chessboard:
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
        if int(self.cols) < 2 or int(self.rows) < 2:
            raise InputError("board", f"a chessboard needs at least 2x2 inner corners, got {self.cols}x{self.rows}")
        if not float(self.square_m) > 0:
            raise InputError("square", f"square size must be positive [m], got {self.square_m}")
        object.__setattr__(self, "cols", int(self.cols))
        object.__setattr__(self, "rows", int(self.rows))
        object.__setattr__(self, "square_m", float(self.square_m))

    @property
    def n_corners(self) -> int:
        return self.cols * self.rows

    @property
    def pattern_size(self) -> tuple[int, int]:
        """OpenCV's ``patternSize``: (inner corners per row, per column)."""
        return (self.cols, self.rows)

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

    def rotated_ids(self) -> np.ndarray:
        """Corner ids after a 180 deg turn of the board (the ambiguity of symmetric boards)."""
        return np.arange(self.n_corners)[::-1].copy()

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


Target = Chessboard | CharucoBoard


def parse_board(text: str, square_m: float, *, marker_m: float | None = None,
                dictionary: str = "DICT_4X4_50") -> Target:
    """``"6x4"`` -> ``Chessboard(6, 4, square_m)`` (inner corners); with ``marker_m``
    -> ``CharucoBoard`` of ``6x4`` *squares*."""
    m = re.fullmatch(r"\s*(\d+)\s*[xX*,]\s*(\d+)\s*", str(text))
    if not m:
        raise InputError("--board", f"expected COLSxROWS (e.g. 6x4 inner corners), got {text!r}")
    a, b = int(m.group(1)), int(m.group(2))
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
    except KeyError as exc:
        raise InputError(where, f"board description lacks key {exc.args[0]!r}") from None
    except (TypeError, ValueError) as exc:
        raise InputError(where, f"bad board description: {exc}") from None
    raise InputError(where, f"unknown board type {kind!r}; expected 'chessboard' or 'charuco'")


__all__ = [
    "CharucoBoard",
    "Chessboard",
    "Target",
    "parse_board",
    "target_from_dict",
]
