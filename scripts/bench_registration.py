"""Time depth-to-colour registration of the shipped Kinect frame: the kernel against the first implementation.

    OMP_NUM_THREADS=1 python scripts/bench_registration.py [--repeats 30] [--json]

Both run in the same process on the same frame (``tests/data/kinect/pyk4a_recording.mkv``,
640x576 depth onto 1280x720 colour), alternating, so machine load affects both alike; the
numbers are medians per frame of the wall clock and of the process's CPU time (which load
inflates less) [ms], and the old/new ratios. The first implementation is the test reference
``tests/registration_reference.py``; the two outputs are checked equal before timing.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from registration_reference import register_depth_reference  # noqa: E402

from rgbde.geometry.conventions import ms_from_s  # noqa: E402
from rgbde.recordings import DepthRegistration, KinectRecording  # noqa: E402


def _times(fn, depth, repeats: int) -> tuple[list[float], list[float]]:
    wall, cpu = [], []
    for _ in range(repeats):
        w0, c0 = time.perf_counter(), time.process_time()
        fn(depth)
        cpu.append(time.process_time() - c0)
        wall.append(time.perf_counter() - w0)
    return wall, cpu


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=30, help="frames timed for the kernel (default 30)")
    parser.add_argument("--old-repeats", type=int, default=5, help="frames timed for the first implementation")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)
    rec = KinectRecording(ROOT / "tests" / "data" / "kinect" / "pyk4a_recording.mkv")
    depth = next(rec.captures(("depth",))).depth.image
    t0 = time.perf_counter()
    reg = DepthRegistration(rec.depth_camera, rec.rgb_camera, rec.T_rgb_depth)
    setup_s = time.perf_counter() - t0
    new = reg(depth)  # compiles the kernel, or loads numba's cache
    old = register_depth_reference(reg, depth)
    if not np.array_equal(new, old):
        print("the kernel and the first implementation disagree", file=sys.stderr)
        return 1
    new_wall, new_cpu, old_wall, old_cpu = [], [], [], []
    rounds = max(args.old_repeats, 1)
    for i in range(rounds):  # alternate, so a change of load hits both
        w, c = _times(reg, depth, -(-args.repeats // rounds))
        new_wall += w
        new_cpu += c
        w, c = _times(lambda d: register_depth_reference(reg, d), depth, 1)
        old_wall += w
        old_cpu += c
    result = {
        "frame": f"{rec.depth_camera.width}x{rec.depth_camera.height} -> {rec.rgb_camera.width}x{rec.rgb_camera.height}",
        "valid_depth_pixels": int(np.count_nonzero(depth > 0)),
        "setup_ms": round(ms_from_s(setup_s), 1),
        "new_ms": round(ms_from_s(float(np.median(new_wall))), 2),
        "new_cpu_ms": round(ms_from_s(float(np.median(new_cpu))), 2),
        "old_ms": round(ms_from_s(float(np.median(old_wall))), 1),
        "old_cpu_ms": round(ms_from_s(float(np.median(old_cpu))), 1),
        "new_frames": len(new_wall), "old_frames": len(old_wall),
    }
    result["speedup"] = round(result["old_ms"] / result["new_ms"], 1)
    result["speedup_cpu"] = round(result["old_cpu_ms"] / result["new_cpu_ms"], 1)
    if args.json:
        print(json.dumps(result))
    else:
        for k, v in result.items():
            print(f"{k:>20}: {v}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
