"""A panel like the paper's Fig. 6: events, last timestamps, RGB and depth of one frame."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from rgbde.events.display import event_image, last_timestamp_rgb
from rgbde.geometry.conventions import ms_from_us, s_from_us
from rgbde.viz.images import depth_to_colour

WINDOW_US = 33_333  # events over the 33 ms before the frame, as the trackers see them


def frame_panel(seq, index: int, path: str | os.PathLike, *, window_us: int = WINDOW_US) -> Path:
    """Write a 2x2 PNG panel for frame ``index`` of ``seq`` (a ``rgbde.io.Sequence``).

    Top: events of ``[t_i - window_us, t_i)`` as a polarity image and as a
    last-timestamp image; bottom: the RGB frame and its colour-mapped depth.
    """
    from rgbde.viz.plots import agg_pyplot, save_figure

    plt = agg_pyplot()

    n = seq.num_frames
    if not -n <= index < n:
        from rgbde.errors import InputError

        raise InputError("frame", f"frame index {index} outside 0..{n - 1}")
    index = index % n
    t1 = int(seq.frame_t_us[index])
    t0 = t1 - int(window_us)
    events = seq.events_between(t0, t1)
    cam = seq.event_camera
    rgb, depth = seq.frame(index)
    panels = [
        (event_image(events, cam.width, cam.height, saturation=2), f"events [{ms_from_us(t0):.1f}, {ms_from_us(t1):.1f}) ms: {len(events)}"),
        (last_timestamp_rgb(events, cam.width, cam.height, t0, t1), "last timestamp (dark = old)"),
        (np.asarray(rgb), f"RGB frame {index} at {s_from_us(t1):.3f} s"),
        (depth_to_colour(np.asarray(depth)), "depth (turbo, black = missing)"),
    ]
    fig, axes = plt.subplots(2, 2, figsize=(10, 6.2), dpi=110)
    for ax, (img, title) in zip(axes.ravel(), panels):
        ax.imshow(img)
        ax.set_title(title, fontsize=9)
        ax.axis("off")
    return save_figure(fig, path)
