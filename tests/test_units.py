"""Every unit conversion goes through ``rgbde.geometry.conventions`` (README, docs/conventions.md).

The scan reads the code (not docstrings) of every module for a multiplication or
division by a bare unit factor (1000, 1e3, 1e6, 1e-3, 1e-6, 1e9, 1e-9) and for
numpy's or math's degree/radian functions; conventions.py is where those live.
"""

import ast
import math
from pathlib import Path

import numpy as np

from rgbde.geometry import conventions as cv

PACKAGE = Path(__file__).resolve().parents[1] / "rgbde"
FACTORS = {1000, 1e3, 1e6, 1e-3, 1e-6, 1e9, 1e-9}
ANGLE_FUNCTIONS = {"deg2rad", "rad2deg", "degrees", "radians"}

# Not unit conversions: (module, source of the expression) -> why.
NOT_CONVERSIONS = {
    ("calib/detection.py", "1e-6 * max(s[0], 1e-12)"): "a relative rank tolerance of a singular-value test",
    ("learn/train.py", "cfg.seed * 1000"): "torch seeds of the initial weights and of dropout, not a unit",
}
# Files other engineers are writing right now (live tracking, IMU and event-pattern calibration);
# issue 27 leaves their conversions to them when they land.
IN_FLIGHT = ("live/", "calib/event_", "calib/imu", "recordings/imu", "synth/calibration", "cli/cmd_calibrate.py",
             "cli/cmd_track.py", "cli/cmd_record.py", "cli/cmd_simulate.py", "track/stream.py")


def bare_conversions(source: str) -> list[tuple[int, str]]:
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.BinOp) and isinstance(node.op, (ast.Mult, ast.Div)):
            if any(isinstance(side, ast.Constant) and type(side.value) in (int, float) and side.value in FACTORS
                   for side in (node.left, node.right)):
                found.append((node.lineno, ast.get_source_segment(source, node)))
        elif (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
              and node.func.attr in ANGLE_FUNCTIONS and isinstance(node.func.value, ast.Name)
              and node.func.value.id in ("np", "numpy", "math")):
            found.append((node.lineno, ast.get_source_segment(source, node)))
    return found


def test_the_scan_finds_bare_conversions():
    code = "a = d * 1000.0\nb = t_us / 1e6\nc = np.deg2rad(x)\nd = math.degrees(y)\ne = 2 * x\nf = x * S_PER_US\n"
    assert [line for line, _ in bare_conversions(code)] == [1, 2, 3, 4]


def test_no_bare_unit_conversion_outside_conventions():
    offenders = []
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE).as_posix()
        if rel == "geometry/conventions.py" or rel.startswith(IN_FLIGHT):
            continue
        for line, text in bare_conversions(path.read_text(encoding="utf-8")):
            if (rel, text) not in NOT_CONVERSIONS:
                offenders.append(f"rgbde/{rel}:{line}: {text}")
    assert not offenders, "use rgbde.geometry.conventions:\n" + "\n".join(offenders)


def test_named_conversions_give_the_values_they_replaced():
    t_us = np.array([0, 7, 10_700, 33_333, 2**40 + 3], dtype=np.int64)
    np.testing.assert_array_equal(cv.s_from_us(t_us), t_us / 1e6)
    np.testing.assert_array_equal(t_us * cv.S_PER_US, t_us * 1e-6)
    np.testing.assert_array_equal(cv.ms_from_us(t_us), t_us / 1e3)
    assert cv.US_PER_MS * 33 == 33_000 and isinstance(cv.US_PER_MS, int)
    x = np.random.default_rng(0).uniform(-720.0, 720.0, 1000)
    np.testing.assert_array_equal(cv.rad_from_deg(x), np.deg2rad(x))
    assert all(float(cv.rad_from_deg(v)) == math.radians(v) for v in x)
    assert all(float(cv.deg_from_rad(v / 100)) == math.degrees(v / 100) for v in x)
    np.testing.assert_array_equal(cv.mm_from_m(x), x * 1000.0)
    np.testing.assert_array_equal(cv.ms_from_s(x), x * 1e3)
