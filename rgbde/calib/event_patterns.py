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

**Moving** (a printed board swept by hand). Over a short window (``window_ms``,
``T``) the board's image motion is close to an affine flow ``u(x) = v + A (x - c)``.

1. *Flow*: contrast maximisation (Gallego, Rebecq, Scaramuzza, CVPR 2018): the
   flow whose image of warped events ``x - u(x) (t - t_ref)`` has the largest
   variance, ``t_ref`` the window's middle. A translation on three ever finer
   grids (the image smoothed as wide as the grid's step), then the affine flow by
   Nelder-Mead from an explicit first simplex. The image is smoothed by a 1 px
   Gaussian and the events dithered over their pixels: on the bare pixel lattice
   a flow with ``vx = 0`` or ``vy = 0`` keeps the events on whole pixels and wins
   over the true flow.
2. *Log image at t_ref*: the *signed* warped image ``H`` holds, at each scene
   point, the events its edges fired while they swept ``|u| T`` pixels:
   ``H = -(T / C) u . grad L`` (brightness constancy, ``L`` the log intensity at
   ``t_ref``, ``C`` the contrast threshold). ``reconstruct_log_image`` solves this
   for ``L`` in least squares, one equation per pixel along the local flow
   direction (``L(q + e) - L(q) = -(H(q) + H(q + e)) / (2 |u(q)| T)``, the
   trapezoid rule, so the derivative and the data sit at the same half pixel),
   with ``L = 0`` outside the board's region (``board_region``: the convex hull
   of the warped events, a board being convex) and a robust (Huber) smoothness
   between neighbours: the data fix each flow line up to the errors of its
   event counts, which accumulate along it (streaks); the smoothness evens the
   lines out against each other and gives way at the board's edges. Integrating
   ``H`` along one direction instead keeps a constant per flow line wherever a
   line's sum is not zero, which it is not once the speed and direction vary
   over the board (the affine part), and a cumulative sum puts every edge half a
   pixel behind the flow. The corners of one window are shifted together by a
   fraction of a pixel along the flow (as if taken ~0.4 ms early); a shift of a
   whole view is taken up by its pose and leaves the intrinsics alone.
3. *Views*: the recording is cut into segments of activity (quiet gaps of
   ``quiet_ms``); in each, the ``windows_per_segment`` non-overlapping windows of
   most events are used (the board moves fastest there). A window whose flow
   does not sharpen the events (``min_contrast_gain``), that moved under a pixel,
   or whose detected chessboard has a corner off the smooth grid of the others
   (``grid_outlier_px``, ``"corner outlier"``) is rejected with its reason.

We chose this over time surfaces because a time surface of a moving board ramps
across each square (its corners are not X-junctions a chessboard detector finds),
over plain motion-compensated event images because those show edges only, not
squares, and over a learned reconstruction because no maintained package ships
its weights (nothing downloads at run time). The corners refer to ``t_ref``
(``EventView.how["t_ref_us"]``): that is where the truth is compared
(``tests/test_calib_event_moving.py``).

Convention: pixel (0, 0) is the centre of the top-left pixel; times in integer
microseconds; images (H, W) uint8.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from rgbde.errors import InputError
from rgbde.geometry.conventions import s_from_ms, s_from_us, us_from_s

#: Gaussian smoothing of the warped-event image whose variance the flow maximises [px].
SHARPNESS_SIGMA_PX = 1.0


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
        if prev_map is not None and t_mid - prev_t <= us_from_s(s_from_ms(max_gap_ms)):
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
    return events_xy - _flow_at(events_xy, centre, params) * dt_s[:, None]


def _flow_at(xy: np.ndarray, centre: np.ndarray, params: np.ndarray) -> np.ndarray:
    """The affine flow ``v + A (x - c)`` [px/s] at the points ``xy`` (N, 2)."""
    params = np.asarray(params, np.float64)
    A = params[2:6].reshape(2, 2) if params.size >= 6 else np.zeros((2, 2))
    return params[None, :2] + (xy - centre) @ A.T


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


def _sharpness(params, xy, dt, centre, size, sigma_px: float = SHARPNESS_SIGMA_PX) -> float:
    """Minus the variance of the warped-event image smoothed by a Gaussian of ``sigma_px``.

    The smoothing matters: bilinear voting spreads an event over up to four pixels,
    so an unsmoothed image is sharpest for any flow that keeps the events on whole
    pixels (a flow with vx = 0 or vy = 0 wins by a large margin over the true one);
    ``estimate_flow`` also dithers the events over their pixels for the same reason.
    """
    import cv2

    img = _splat(_warp(xy, dt, centre, np.asarray(params)), size).astype(np.float32)
    return -float(np.var(cv2.GaussianBlur(img, (0, 0), sigma_px)))


def estimate_flow(xy: np.ndarray, dt_s: np.ndarray, size: tuple[int, int], *, max_speed_px_s: float = 1500.0,
                  affine: bool = True, max_events: int = 20_000) -> tuple[np.ndarray, np.ndarray, float]:
    """The affine flow that maximises the contrast of the warped events (see the module docstring).

    Returns ``(params, centre, gain)``: ``params`` = (vx, vy [px/s], a11, a12, a21, a22 [1/s]), the flow at a
    pixel ``x`` being ``(vx, vy) + A (x - centre)``; ``gain``: the variance of the warped-event image over that
    of the unwarped one (about 1: the warp did not sharpen the events).
    """
    from scipy.optimize import minimize

    centre = xy.mean(axis=0)
    # each event spread over its pixel's area (a fixed dither): on the pixel lattice, a flow with vx = 0 or vy = 0
    # keeps the events on whole pixels and looks sharper than the true flow even after the smoothing
    xy = xy + np.random.default_rng(0).uniform(-0.5, 0.5, xy.shape)
    coarse = slice(None, None, max(1, len(xy) // 8000))
    fine = slice(None, None, max(1, len(xy) // max_events))
    half_window_s = float(np.abs(dt_s).max()) if dt_s.size else 0.0
    best, best_v = np.inf, np.zeros(2)
    for step in (max_speed_px_s / 4, max_speed_px_s / 16, max_speed_px_s / 64):  # coarse to fine, 9 x 9 each
        sigma = max(SHARPNESS_SIGMA_PX, 0.5 * step * half_window_s)  # the smoothing as wide as the grid's step
        c0, best = best_v.copy(), np.inf
        for vx in np.arange(-4, 5) * step + c0[0]:
            for vy in np.arange(-4, 5) * step + c0[1]:
                s = _sharpness(np.array([vx, vy]), xy[coarse], dt_s[coarse], centre, size, sigma)
                if s < best:
                    best, best_v = s, np.array([vx, vy])
    x0 = np.concatenate([best_v, np.zeros(4)]) if affine else best_v
    scale = np.array([20.0, 20.0, 2.0, 2.0, 2.0, 2.0])[:x0.size]
    xs, ds = xy[fine], dt_s[fine]
    # an explicit first simplex (20 px/s, 1 /s): scipy's default steps 0.025 % of a zero entry, so the affine
    # terms (all zero at the start) and a zero velocity component would never move
    z0 = x0 / scale
    simplex = np.vstack([z0, z0 + np.diag(np.array([1.0, 1.0, 0.5, 0.5, 0.5, 0.5])[:z0.size])])
    res = minimize(lambda z: _sharpness(z * scale, xs, ds, centre, size), z0, method="Nelder-Mead",
                   options={"xatol": 1e-3, "fatol": 1e-9, "maxiter": 800 if affine else 200,
                            "initial_simplex": simplex})
    params = res.x * scale
    gain = _sharpness(params, xs, ds, centre, size) / _sharpness(np.zeros(2), xs, ds, centre, size)
    return params, centre, float(gain)


def board_region(signed_abs: np.ndarray, *, min_count: float = 2.0, margin_px: int = 2) -> np.ndarray:
    """(H, W) bool: the convex hull of the pixels with at least ``min_count`` warped events, grown by ``margin_px``.

    A board is convex, so its image at t_ref lies inside the hull of its edges' events; isolated noise events
    (one per pixel) stay below ``min_count``.
    """
    import cv2

    ys, xs = np.nonzero(signed_abs >= min_count)
    mask = np.zeros(signed_abs.shape, np.uint8)
    if xs.size < 3:
        return mask.astype(bool)
    hull = cv2.convexHull(np.stack([xs, ys], axis=1).astype(np.int32))
    cv2.fillConvexPoly(mask, hull, 1)
    if margin_px > 0:
        mask = cv2.dilate(mask, np.ones((2 * margin_px + 1, 2 * margin_px + 1), np.uint8))
    return mask.astype(bool)


def reconstruct_log_image(signed: np.ndarray, flow_px_s: np.ndarray, window_s: float, region: np.ndarray, *,
                          smoothness: float = 1.0, edge_step: float = 0.5, iterations: int = 3) -> np.ndarray:
    """Log intensity [contrast steps] at t_ref from the signed warped-event image, by least squares.

    Args:
        signed: (H, W) signed warped-event counts ``H`` (positive minus negative events).
        flow_px_s: (H, W, 2) the flow [px/s] at every pixel.
        window_s: the window's length ``T`` [s].
        region: (H, W) bool, where the board may be (``board_region``); the log image is 0 outside.

    The unknown ``L`` (pixels of ``region``'s bounding box, 3 px grown) solves, in least squares,
    ``L(q + e) - L(q) = -(H(q) + H(q + e)) / (2 |u(q)| T)`` for every pixel ``q``, ``e`` the unit flow direction
    at ``q`` (the module docstring's relation integrated over one pixel by the trapezoid rule, ``L(q + e)`` and
    ``H(q + e)`` bilinear), ``L = 0`` outside ``region`` (the background) and ``w (L(q + 1) - L(q)) = 0`` along
    both axes, a robust (Huber) smoothness by ``iterations`` reweighted solves: ``w = smoothness`` where the step
    is under ``edge_step`` [contrast steps], ``smoothness * sqrt(edge_step / |step|)`` across larger ones. The
    data fix ``L`` along each flow line up to the errors of its event counts, which accumulate along the line
    and show as streaks; the smoothness evens the lines out against each other (the flow says nothing across
    itself), and its robust weights keep it off the board's edges, so the squares stay sharp. Returns (H, W)
    float64, 0 outside the box.
    """
    from scipy.sparse import coo_matrix, diags
    from scipy.sparse.linalg import spsolve

    h, w = signed.shape
    ys, xs = np.nonzero(region)
    out = np.zeros((h, w))
    if xs.size == 0:
        return out
    x0, x1 = max(0, xs.min() - 3), min(w, xs.max() + 4)
    y0, y1 = max(0, ys.min() - 3), min(h, ys.max() + 4)
    bw, bh = x1 - x0, y1 - y0
    n = bw * bh
    Hb = signed[y0:y1, x0:x1]
    ub = flow_px_s[y0:y1, x0:x1].reshape(-1, 2)
    inside = region[y0:y1, x0:x1].ravel()
    gy, gx = np.mgrid[0:bh, 0:bw]
    gx, gy = gx.ravel().astype(np.float64), gy.ravel().astype(np.float64)
    speed = np.hypot(ub[:, 0], ub[:, 1])
    e = ub / np.maximum(speed, 1e-9)[:, None]
    px, py = gx + e[:, 0], gy + e[:, 1]
    ok = (px >= 0) & (px <= bw - 1) & (py >= 0) & (py <= bh - 1) & (speed > 0)
    rows, cols, vals, rhs = [], [], [], []
    # data rows: bilinear L(q + e) - L(q)
    idx = np.nonzero(ok)[0]
    m = idx.size
    xf, yf = np.floor(px[idx]).astype(np.int64), np.floor(py[idx]).astype(np.int64)
    fx, fy = px[idx] - xf, py[idx] - yf
    xf1, yf1 = np.minimum(xf + 1, bw - 1), np.minimum(yf + 1, bh - 1)
    h_next = np.zeros(m)
    for xx, yy, k in ((xf, yf, (1 - fx) * (1 - fy)), (xf1, yf, fx * (1 - fy)), (xf, yf1, (1 - fx) * fy),
                      (xf1, yf1, fx * fy)):
        rows.append(np.arange(m))
        cols.append(yy * bw + xx)
        vals.append(k)
        h_next += k * Hb[yy, xx]
    rows.append(np.arange(m))
    cols.append(idx)
    vals.append(-np.ones(m))
    rhs.append(-(Hb.ravel()[idx] + h_next) / (2.0 * speed[idx] * window_s))
    r = m
    # background rows: L = 0 outside the region
    bg = np.nonzero(~inside)[0]
    rows.append(r + np.arange(bg.size))
    cols.append(bg)
    vals.append(np.ones(bg.size))
    rhs.append(np.zeros(bg.size))
    r += bg.size
    A_data = coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(r, n)).tocsr()
    b_data = np.concatenate(rhs)
    # smoothness between neighbours along both axes, robust (Huber, by reweighting): full weight where the step
    # is under edge_step, less across the board's edges, so that it evens out the flow lines, not the squares
    pairs = [(a, a + d) for d, valid in ((1, gx < bw - 1), (bw, gy < bh - 1)) for a in [np.nonzero(valid)[0]]]
    i0 = np.concatenate([p[0] for p in pairs])
    i1 = np.concatenate([p[1] for p in pairs])
    m = i0.size
    D = coo_matrix((np.r_[-np.ones(m), np.ones(m)], (np.r_[np.arange(m), np.arange(m)], np.r_[i0, i1])),
                   shape=(m, n)).tocsr()
    normal, rhs_n = (A_data.T @ A_data).tocsc(), A_data.T @ b_data
    weight = np.full(m, smoothness ** 2)
    sol = np.zeros(n)
    for _ in range(max(1, int(iterations))):
        sol = spsolve((normal + D.T @ diags(weight) @ D).tocsc(), rhs_n)  # the normal equations: sparse, banded
        step = np.abs(D @ sol)
        weight = smoothness ** 2 * np.minimum(1.0, edge_step / np.maximum(step, 1e-12))
    out[y0:y1, x0:x1] = sol.reshape(bh, bw)
    return out


def moving_views(events: np.ndarray, size: tuple[int, int], *, window_ms: float = 15.0, quiet_ms: float = 30.0,
                 windows_per_segment: int = 3, min_events: int | None = None, min_contrast_gain: float = 1.05,
                 name: str = "view") -> list[EventView]:
    """Board images of a board swept by hand (see the module docstring), one per chosen window."""
    t = events["t"]
    if t.size == 0:
        return []
    w, h = size
    min_events = int(0.05 * w * h) if min_events is None else min_events
    win = int(us_from_s(s_from_ms(window_ms)))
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
            dt = s_from_us(ev["t"] - t_ref)
            params, centre, gain = estimate_flow(xy, dt, size)
            warped = _warp(xy, dt, centre, params)
            signed = _splat(warped, size, weights=ev["p"].astype(np.float64))
            v = params[:2]
            speed = float(np.hypot(*v))
            how = {"method": "moving", "events": int(ev.size), "t_ref_us": int(round(t_ref)),
                   "flow_px_s": [float(v[0]), float(v[1])], "flow_affine_per_s": [float(a) for a in params[2:]],
                   "flow_centre_px": [float(c) for c in centre], "contrast_gain": round(gain, 3)}
            if speed * s_from_us(win) < 1.0:
                views.append(EventView(vname, t0, t1, None, how,
                                       reason=f"board moved {speed * s_from_us(win):.2f} px in the window (< 1 px)"))
                continue
            if gain < min_contrast_gain:
                views.append(EventView(vname, t0, t1, None, how,
                                       reason=f"the flow does not sharpen the events (contrast gain {gain:.2f} < "
                                              f"{min_contrast_gain:g}): not one rigid motion"))
                continue
            count = _splat(warped, size)
            region = board_region(count, min_count=max(2.0, 0.1 * float(np.percentile(count, 99.9))))
            gy, gx = np.mgrid[0:h, 0:w]
            flow = _flow_at(np.stack([gx.ravel(), gy.ravel()], axis=1).astype(np.float64), centre, params)
            rec = reconstruct_log_image(signed, flow.reshape(h, w, 2), float(s_from_us(win)), region)
            views.append(EventView(vname, t0, t1, to_uint8(rec), how))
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


def grid_outlier_px(corners: np.ndarray, cols: int, rows: int, *, board_xy: np.ndarray | None = None) -> tuple[int, float]:
    """The corner farthest from a smooth grid through the others: ``(index, distance [px])``.

    Each corner (``corners`` (cols * rows, 2), row by row as OpenCV orders them) is compared with a quadratic
    map from board indices (i, j) to pixels fitted to all the other corners (perspective and lens distortion
    over one board are close to quadratic): a corner the detector put on the wrong junction is pixels off,
    a good one a fraction of a pixel. ``board_xy`` (N, 2): the points' board coordinates [spacings] (circle
    grids); the map is then a homography plus a cubic in (x, y) fitted to what it leaves (the lens): a circle
    grid spans more spacings than a 6x4 chessboard, over which the quadratic alone leaves pixels of perspective
    (on the projected truth of a 4x7 asymmetric grid: 6 px at a corner; this map: under 2 px).
    """
    c = np.asarray(corners, np.float64).reshape(-1, 2)
    if board_xy is not None:
        return _grid_outlier_homography(c, np.asarray(board_xy, np.float64).reshape(-1, 2))
    j, i = np.divmod(np.arange(c.shape[0]), cols)
    basis = np.stack([np.ones(c.shape[0]), i, j, i * i, i * j, j * j], axis=1).astype(np.float64)
    worst, worst_d = 0, 0.0
    for k in range(c.shape[0]):
        keep = np.arange(c.shape[0]) != k
        coef = np.linalg.lstsq(basis[keep], c[keep], rcond=None)[0]
        d = float(np.linalg.norm(basis[k] @ coef - c[k]))
        if d > worst_d:
            worst, worst_d = k, d
    return worst, worst_d


def _grid_outlier_homography(c: np.ndarray, xy: np.ndarray) -> tuple[int, float]:
    """``grid_outlier_px`` for points at board coordinates ``xy`` (N, 2): a homography plus a cubic."""
    import cv2

    x, y = xy[:, 0], xy[:, 1]
    basis = np.stack([np.ones(len(xy)), x, y, x * x, x * y, y * y, x ** 3, x * x * y, x * y * y, y ** 3], axis=1)
    worst, worst_d = 0, 0.0
    for k in range(c.shape[0]):
        keep = np.arange(c.shape[0]) != k
        H, _ = cv2.findHomography(xy[keep], c[keep], 0)
        if H is None:
            continue
        mapped = cv2.perspectiveTransform(xy.reshape(-1, 1, 2), H).reshape(-1, 2)
        coef = np.linalg.lstsq(basis[keep], c[keep] - mapped[keep], rcond=None)[0]
        d = float(np.linalg.norm(mapped[k] + basis[k] @ coef - c[k]))
        if d > worst_d:
            worst, worst_d = k, d
    return worst, worst_d


def detect_event_views(views: list[EventView], size: tuple[int, int], target, *, options=None, source: str = "",
                       max_grid_outlier_px: float = 3.0):
    """A ``Detection`` per view (views without an image are rejected with their reason).

    A chessboard (or circle grid) found with a corner (centre) more than ``max_grid_outlier_px`` off the smooth grid of the others
    (``grid_outlier_px``) is rejected as ``"corner outlier"``: an image made from events can have a junction
    the detector misplaces, and one such corner would bias the whole calibration.
    """
    from dataclasses import replace

    from rgbde.calib.targets import Chessboard, CircleGrid, DetectOptions, Detection, detect

    options = DetectOptions() if options is None else options
    out = []
    for v in views:
        label = f"{source}#{v.name}" if source else v.name
        if v.image is None:
            out.append(Detection(label, size, False, reason="no image", detail=v.reason or ""))
            continue
        d = detect(v.image, target, path=label, options=options)
        if d.ok and isinstance(target, (Chessboard, CircleGrid)) and d.corners is not None:
            xy = target.object_points()[d.ids, :2] / target.square_m if isinstance(target, CircleGrid) else None
            k, dist = grid_outlier_px(d.corners, target.cols, target.rows, board_xy=xy)
            if dist > max_grid_outlier_px:
                d = replace(d, ok=False, reason="corner outlier",
                            detail=f"corner {k} is {dist:.1f} px off the smooth grid of the others "
                                   f"(> {max_grid_outlier_px:g} px)")
        out.append(d)
    return out


def calibrate_intrinsics_events(path, pattern: str, target, *, model: str = "auto", folds=None, options=None,
                                min_views: int = 4, save_views=None, **kwargs):
    """Event-only intrinsics: board images from ``path`` (``event_views``), detection, Zhang calibration.

    Returns ``(IntrinsicsRun, views)``; ``save_views``: a folder to write each view's image to (PNG, by view name).
    """
    from rgbde.calib.circle_bias import calibrate_intrinsics_target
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
    result, obs = calibrate_intrinsics_target(obs, target, model=model, folds=folds)
    return IntrinsicsRun(target, detections, result, obs), views


__all__ = ["EventView", "blink_bursts", "blinking_views", "calibrate_intrinsics_events", "detect_event_views",
           "board_region", "estimate_flow", "event_views", "grid_outlier_px", "load_event_file", "moving_views",
           "reconstruct_log_image", "to_uint8"]
