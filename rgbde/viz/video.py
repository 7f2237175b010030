"""Overlay videos (MP4): each tracker's silhouette over the RGB frames beside ground truth (paper Fig. 7)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from rgbde.errors import InputError
from rgbde.io.atomic import commit_file, make_parent_folders, remove_path

COLOURS = [(255, 80, 80), (80, 160, 255), (80, 220, 80), (255, 200, 40), (200, 80, 255)]  # RGB


def overlay_video(seq, runs: dict, path: str | os.PathLike, *, mesh, renderer=None, fps: float | None = None,
                  scale: float | None = None) -> Path:
    """Write an MP4 of the sequence's RGB frames with silhouette outlines.

    Args:
        seq: the sequence (``rgbde.io.Sequence``).
        runs: tracker name -> ``TrackingRun`` (same ``kept`` frames for all).
        mesh: the object's mesh; ``renderer``: a ``rgbde.render.Renderer`` to reuse.
        scale: output size relative to the RGB frames (default: 640 pixels wide at most).
    Ground truth is drawn in white; trackers in colours, with their names.
    """
    import cv2

    from rgbde.render import Renderer

    path = Path(path)
    if path.suffix.lower() != ".mp4":
        raise InputError(path, "a video path must end in .mp4")
    if path.is_dir():
        raise InputError(path, "is a folder; expected a file path")
    make_parent_folders(path)
    renderer = renderer or Renderer()
    names = list(runs)
    kept = runs[names[0]].kept
    if scale is None:
        scale = min(1.0, 640.0 / seq.rgb_camera.width)
    cam = seq.rgb_camera.scaled(scale)
    rate = fps or runs[names[0]].fps
    tmp = path.with_name(f".{path.stem}.tmp-{os.getpid()}{path.suffix}")
    writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), float(rate), (cam.width, cam.height))
    if not writer.isOpened():
        raise InputError(path, "OpenCV could not open an MP4 writer for it")
    try:
        for k, i in enumerate(kept):
            rgb, _ = seq.frame(int(i))
            img = cv2.resize(np.asarray(rgb), (cam.width, cam.height), interpolation=cv2.INTER_AREA)
            outline(img, renderer.render(mesh, seq.T_rgb_obj[i], cam).mask, (255, 255, 255))
            for n, name in enumerate(names):
                colour = COLOURS[n % len(COLOURS)]
                T = runs[name].T_est[k]
                if np.all(np.isfinite(T)) and T[2, 3] > 0:
                    outline(img, renderer.render(mesh, T, cam).mask, colour)
                flag = " FAIL" if runs[name].failed[k] else ""
                cv2.putText(img, name + flag, (10, 22 + 20 * n), cv2.FONT_HERSHEY_SIMPLEX, 0.55, colour, 2)
            cv2.putText(img, f"frame {int(i)}  ground truth", (10, cam.height - 12), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                        (255, 255, 255), 1)
            writer.write(np.ascontiguousarray(img[..., ::-1]))
    except BaseException:
        writer.release()
        remove_path(tmp)
        raise
    writer.release()
    commit_file(tmp, path)
    return path


def outline(img: np.ndarray, mask: np.ndarray, colour) -> None:
    import cv2

    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    cv2.drawContours(img, contours, -1, colour, 2)
