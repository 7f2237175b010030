"""Board images from events alone, for cameras without frames: a blinking board, or a board moved by hand.

Both methods turn an event recording into one grey image per view; the images then
go through the same detection (``rgbde.calib.targets.detect``), per-view
accept/reject reasons and Zhang calibration (``rgbde.calib.intrinsics``) as frames.

**Blinking** (the board on a screen that switches between the board and dark). A
switch makes nearly every pixel of the screen fire within a few milliseconds: the
event rate in 1 ms bins shows a burst per switch. Bursts whose pixel maps agree
(correlation of their per-pixel event counts >= ``same_view_correlation``) and that
follow each other within ``max_gap_ms`` belong to one view (one board pose). Per
burst, the count of positive minus negative events per pixel is the log-intensity
step over the switch in units of the contrast threshold; its sign flips with the
switch (dark -> board: positive), so the view's image is the sum over its bursts of
``sign(burst) * (pos - neg)``: bright where the board is white, about a fifth of
that on black squares, zero where the screen is not. The per-pixel random phase of
the event threshold dithers the count across edges, and several switches average
it, so the image's edges carry sub-pixel positions. A view needs an on and an off
switch.

**Moving** (a printed board swept by hand). Over a short window (``window_ms``) the
board's image motion is close to an affine flow ``u(x) = v + A (x - c)``; contrast
maximisation (Gallego, Rebecq, Scaramuzza, CVPR 2018) finds it as the flow whose
image of warped events ``x - u(x) (t - t_ref)`` is sharpest (largest variance),
first a translation on a coarse grid, then the affine flow by Nelder-Mead. The
*signed* warped image ``H`` then holds, at each scene point, the events its edges
fired while they swept ``|u| T`` pixels: ``H = -(|u| T / C) dL/ds`` along the flow
direction ``s`` (brightness constancy, ``L`` the log intensity at ``t_ref``). So
``L`` is recovered, up to a constant per line, by integrating ``-H`` along the flow
(from both ends, averaged, so a noise event shifts half a line): a board image,
sharp at ``t_ref``, with no learned reconstruction and no weights to download. We
chose this over time surfaces because a time surface of a moving board ramps
across each square (its corners are not X-junctions a chessboard detector finds),
and over plain motion-compensated event images because those show edges only,
not squares. Windows are taken where the board moves fastest: the recording is cut
into segments of activity (quiet gaps of ``quiet_ms``), and in each the
``windows_per_segment`` windows of most events are used.

Convention: pixel (0, 0) is the centre of the top-left pixel; times in integer
microseconds; images (H, W) uint8.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from rgbde.errors import InputError


@dataclass(frozen=True)
class EventView:
    """One board image made from events: its name, time span [us], image (H, W) uint8 and how it was made."""

    name: str
    t0_us: int
    t1_us: int
    image: np.ndarray | None
    how: dict = field(default_factory=dict)
    reason: str | None = None  # set when no image could be made (the view is rejected before detection)

    def to_dict(self) -> dict:
        return {"name": self.name, "t0_us": int(self.t0_us), "t1_us": int(self.t1_us), **self.how,
                **({"reason": self.reason} if self.reason else {})}


def load_event_file(path) -> tuple[np.ndarray, tuple[int, int]]:
    """All events of ``path`` (any format of ``rgbde.recordings.event_files``) and the sensor size (W, H)."""
    from rgbde.recordings.event_files import open_events, read_events

    src = open_events(path)
    size = getattr(src, "sensor_size", None)
    if size is None:
        raise InputError(path, "does not say its sensor size")
    size = tuple(int(v) for v in size)
    events = read_events(path)
    if events.size == 0:
        raise InputError(path, "holds no events")
    return events, size


def to_uint8(image: np.ndarray, *, lo_pct: float = 0.5, hi_pct: float = 99.5) -> np.ndarray:
    """Linear stretch of ``image`` between two percentiles of its non-zero pixels to 0-255."""
    nz = image[image != 0]
    if nz.size == 0:
        return np.zeros(image.shape, np.uint8)
    lo, hi = min(0.0, float(np.percentile(nz, lo_pct))), float(np.percentile(nz, hi_pct))
    if hi <= lo:
        hi = lo + 1.0
    return np.clip(np.rint((image - lo) / (hi - lo) * 255.0), 0, 255).astype(np.uint8)


def _pixel_counts(events: np.ndarray, size: tuple[int, int], weights=None) -> np.ndarray:
    w, h = size
    idx = events["y"].astype(np.int64) * w + events["x"].astype(np.int64)
    return np.bincount(idx, weights=weights, minlength=w * h).reshape(h, w).astype(np.float64)


# ------------------------------------------------------------------ blinking


def blink_bursts(t_us: np.ndarray, size: tuple[int, int], *, bin_us: int = 1000, min_fraction: float = 0.004,
                 merge_bins: int = 3) -> list[tuple[int, int]]:
    """Index ranges ``(i0, i1)`` into the sorted ``t_us`` of the bursts of a screen switching.

    A bin is in a burst when it holds more than ``max(10 * median bin count, min_fraction * W * H)``
    events; bins closer than ``merge_bins`` are one burst.
    """
    if t_us.size == 0:
        return []
    t0 = int(t_us[0])
    b = (t_us - t0) // bin_us
    counts = np.bincount(b)
    thr = max(10.0 * float(np.median(counts)), min_fraction * size[0] * size[1])
    hot = np.nonzero(counts > thr)[0]
    if hot.size == 0:
        return []
    runs, start, prev = [], hot[0], hot[0]
    for k in hot[1:]:
        if k - prev > merge_bins:
            runs.append((start, prev))
            start = k
        prev = k
    runs.append((start, prev))
    out = []
    for a, z in runs:
        i0 = int(np.searchsorted(t_us, t0 + (a - 1) * bin_us))
        i1 = int(np.searchsorted(t_us, t0 + (z + 2) * bin_us))
        out.append((i0, i1))
    return out


def blinking_views(events: np.ndarray, size: tuple[int, int], *, same_view_correlation: float = 0.8,
                   max_gap_ms: float = 500.0, name: str = "view") -> list[EventView]:
    """One ``EventView`` per board pose of a blinking recording (see the module docstring)."""
    bursts = blink_bursts(events["t"], size)
    groups: list[list] = []
    prev_map, prev_t = None, None
    for i0, i1 in bursts:
        ev = events[i0:i1]
        signed = _pixel_counts(ev, size, weights=ev["p"].astype(np.float64))
        total = _pixel_counts(ev, size)
        sign = 1.0 if signed.sum() >= 0 else -1.0
        t_mid = int(ev["t"][len(ev) // 2])
        same = False
        if prev_map is not None and t_mid - prev_t <= max_gap_ms * 1000:
            a, b = total.ravel() - total.mean(), prev_map.ravel() - prev_map.mean()
            denom = np.sqrt((a * a).sum() * (b * b).sum())
            same = denom > 0 and float(a @ b / denom) >= same_view_correlation
        if not same:
            groups.append([])
        groups[-1].append((int(ev["t"][0]), int(ev["t"][-1]), sign, signed))
        prev_map, prev_t = total, t_mid
    views = []
    for k, g in enumerate(groups):
        n_on = sum(1 for b in g if b[2] > 0)
        n_off = len(g) - n_on
        how = {"method": "blinking", "switches": len(g), "on": n_on, "off": n_off}
        vname = f"{name}{k:03d}"
        if n_on == 0 or n_off == 0:
            views.append(EventView(vname, g[0][0], g[-1][1], None, how,
                                   reason=f"only {'on' if n_off == 0 else 'off'} switches ({len(g)}): "
                                          "a blinking view needs the board switched on and off"))
            continue
        acc = sum(b[2] * b[3] for b in g)
        views.append(EventView(vname, g[0][0], g[-1][1], to_uint8(np.maximum(acc, 0.0)), how))
    return views


# ------------------------------------------------------------------ moving


def _warp(events_xy: np.ndarray, dt_s: np.ndarray, centre: np.ndarray, params: np.ndarray) -> np.ndarray:
    """Event positions (N, 2) moved to t_ref by the affine flow ``params`` = (vx, vy, a11, a12, a21, a22)."""
    v = params[:2]
    A = params[2:6].reshape(2, 2) if params.size >= 6 else np.zeros((2, 2))
    flow = v[None, :] + (events_xy - centre) @ A.T
    return events_xy - flow * dt_s[:, None]


def _splat(xy: np.ndarray, size: tuple[int, int], weights: np.ndarray | None = None) -> np.ndarray:
    """Bilinear voting of points (N, 2) into an (H, W) image (points outside are dropped)."""
    w, h = size
    x0 = np.floor(xy[:, 0]).astype(np.int64)
    y0 = np.floor(xy[:, 1]).astype(np.int64)
    fx, fy = xy[:, 0] - x0, xy[:, 1] - y0
    wt = np.ones(len(xy)) if weights is None else weights
    img = np.zeros(w * h)
    for dx, dy, k in ((0, 0, (1 - fx) * (1 - fy)), (1, 0, fx * (1 - fy)), (0, 1, (1 - fx) * fy), (1, 1, fx * fy)):
        xx, yy = x0 + dx, y0 + dy
        ok = (xx >= 0) & (xx < w) & (yy >= 0) & (yy < h)
        img += np.bincount(yy[ok] * w + xx[ok], weights=(wt * k)[ok], minlength=w * h)
    return img.reshape(h, w)


def _sharpness(params, xy, dt, centre, size) -> float:
    img = _splat(_warp(xy, dt, centre, np.asarray(params)), size)
    return -float(np.var(img))


def estimate_flow(xy: np.ndarray, dt_s: np.ndarray, size: tuple[int, int], *, max_speed_px_s: float = 1500.0,
                  affine: bool = True) -> np.ndarray:
    """The affine flow (vx, vy [px/s], A (2x2) [1/s]) that maximises the contrast of the warped events."""
    from scipy.optimize import minimize

    centre = xy.mean(axis=0)
    sub = slice(None, None, max(1, len(xy) // 15000))
    best, best_v = np.inf, np.zeros(2)
    for step in (max_speed_px_s / 6, max_speed_px_s / 30):
        grid = np.arange(-6, 7) * step
        c0 = best_v.copy()
        for vx in grid + c0[0]:
            for vy in grid + c0[1]:
                s = _sharpness(np.array([vx, vy]), xy[sub], dt_s[sub], centre, size)
                if s < best:
                    best, best_v = s, np.array([vx, vy])
    x0 = np.concatenate([best_v, np.zeros(4)]) if affine else best_v
    scale = np.array([20.0, 20.0, 2.0, 2.0, 2.0, 2.0])[:x0.size]
    res = minimize(lambda z: _sharpness(z * scale, xy, dt_s, centre, size), x0 / scale, method="Nelder-Mead",
                   options={"xatol": 1e-3, "fatol": 1e-9, "maxiter": 600 if affine else 200})
    return res.x * scale, centre


def integrate_along(signed: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """``-cumsum`` of ``signed`` along the unit ``direction`` (x, y), from both ends and averaged: the log image
    up to a constant per line (see the module docstring)."""
    import cv2

    h, w = signed.shape
    angle = np.degrees(np.arctan2(direction[1], direction[0]))
    diag = int(np.ceil(np.hypot(w, h))) + 4
    M = cv2.getRotationMatrix2D((w / 2, h / 2), angle, 1.0)  # rotates the image so that direction -> +x
    M[:, 2] += (diag / 2 - w / 2, diag / 2 - h / 2)
    rot = cv2.warpAffine(signed.astype(np.float32), M, (diag, diag), flags=cv2.INTER_LINEAR)
    fwd = np.cumsum(rot, axis=1)
    back = fwd - fwd[:, -1:]  # the same integral started from the other end
    rec = -0.5 * (fwd + back)
    Minv = cv2.invertAffineTransform(M)
    return cv2.warpAffine(rec, Minv, (w, h), flags=cv2.INTER_LINEAR).astype(np.float64)


def moving_views(events: np.ndarray, size: tuple[int, int], *, window_ms: float = 15.0, quiet_ms: float = 30.0,
                 windows_per_segment: int = 1, min_events: int | None = None, name: str = "view") -> list[EventView]:
    """Board images of a board swept by hand (see the module docstring), one per chosen window."""
    t = events["t"]
    if t.size == 0:
        return []
    w, h = size
    min_events = int(0.05 * w * h) if min_events is None else min_events
    win = int(window_ms * 1000)
    bin_us = 1000
    b = (t - t[0]) // bin_us
    counts = np.bincount(b)
    active = counts > max(3.0 * float(np.median(counts)), 0.002 * w * h)
    # segments of activity separated by quiet gaps
    segments, k, n = [], 0, counts.size
    while k < n:
        if not active[k]:
            k += 1
            continue
        start, last = k, k
        while k < n and (active[k] or k - last < quiet_ms):
            if active[k]:
                last = k
            k += 1
        segments.append((start, last + 1))
    views = []
    nb = max(1, win // bin_us)
    for s0, s1 in segments:
        c = counts[s0:s1]
        if c.size < nb:
            continue
        sums = np.convolve(c, np.ones(nb), mode="valid")  # events in each window start
        chosen = []
        for _ in range(windows_per_segment):
            j = int(np.argmax(sums))
            if sums[j] <= 0:
                break
            chosen.append(j)
            sums[max(0, j - nb + 1):j + nb] = -1
        for j in sorted(chosen):
            t0 = int(t[0]) + (s0 + j) * bin_us
            t1 = t0 + win
            vname = f"{name}{len(views):03d}"
            i0, i1 = np.searchsorted(t, [t0, t1])
            ev = events[i0:i1]
            if ev.size < min_events:
                views.append(EventView(vname, t0, t1, None, {"method": "moving", "events": int(ev.size)},
                                       reason=f"too few events ({ev.size} < {min_events})"))
                continue
            t_ref = 0.5 * (t0 + t1)
            xy = np.stack([ev["x"], ev["y"]], axis=1).astype(np.float64)
            dt = (ev["t"] - t_ref) * 1e-6
            params, centre = estimate_flow(xy, dt, size)
            signed = _splat(_warp(xy, dt, centre, params), size, weights=ev["p"].astype(np.float64))
            v = params[:2]
            speed = float(np.hypot(*v))
            how = {"method": "moving", "events": int(ev.size), "t_ref_us": int(round(t_ref)),
                   "flow_px_s": [float(v[0]), float(v[1])], "flow_affine_per_s": [float(a) for a in params[2:]]}
            if speed * win * 1e-6 < 1.0:
                views.append(EventView(vname, t0, t1, None, how,
                                       reason=f"board moved {speed * win * 1e-6:.2f} px in the window (< 1 px)"))
                continue
            rec = integrate_along(signed, v / speed)
            views.append(EventView(vname, t0, t1, to_uint8(rec - np.median(rec[signed == 0]) if np.any(signed == 0)
                                                           else rec), how))
    return views


# ------------------------------------------------------------------ calibration


def event_views(path, pattern: str, **kwargs) -> tuple[list[EventView], tuple[int, int]]:
    """The board images of the event file ``path`` for ``pattern`` (``blinking`` or ``moving``)."""
    events, size = load_event_file(path)
    if pattern == "blinking":
        views = blinking_views(events, size, **kwargs)
        what = "no blinking board (no bursts of events from a screen switching)"
    elif pattern == "moving":
        views = moving_views(events, size, **kwargs)
        what = "no moving board (no segments of activity)"
    else:
        raise InputError("--pattern", f"must be blinking or moving, got {pattern!r}")
    if not views:
        raise InputError(path, f"{what} found in {events.size} events")
    return views, size


def detect_event_views(views: list[EventView], size: tuple[int, int], target, *, options=None, source: str = ""):
    """A ``Detection`` per view (views without an image are rejected with their reason)."""
    from rgbde.calib.targets import DetectOptions, Detection, detect

    options = DetectOptions() if options is None else options
    out = []
    for v in views:
        label = f"{source}#{v.name}" if source else v.name
        if v.image is None:
            out.append(Detection(label, size, False, reason="no image", detail=v.reason or ""))
        else:
            out.append(detect(v.image, target, path=label, options=options))
    return out


def calibrate_intrinsics_events(path, pattern: str, target, *, model: str = "auto", folds=None, options=None,
                                min_views: int = 4, save_views=None, **kwargs):
    """Event-only intrinsics: board images from ``path`` (``event_views``), detection, Zhang calibration.

    Returns ``(IntrinsicsRun, views)``; ``save_views``: a folder to write each view's image to (PNG, by view name).
    """
    from rgbde.calib.intrinsics import calibrate_intrinsics
    from rgbde.calib.pipeline import IntrinsicsRun
    from rgbde.calib.targets import usable

    views, size = event_views(path, pattern, **kwargs)
    detections = detect_event_views(views, size, target, options=options, source=str(path))
    if save_views is not None:
        import cv2
        from pathlib import Path

        for v in views:
            if v.image is not None:
                cv2.imwrite(str(Path(save_views) / f"{v.name}.png"), v.image)
    obs = usable(detections, target, min_views=min_views, what=f"board views of {path}")
    return IntrinsicsRun(target, detections, calibrate_intrinsics(obs, model=model, folds=folds), obs), views


__all__ = ["EventView", "blink_bursts", "blinking_views", "calibrate_intrinsics_events", "detect_event_views",
           "estimate_flow", "event_views", "integrate_along", "load_event_file", "moving_views", "to_uint8"]
