"""PNG reports for people (matplotlib's Agg canvas; no global backend is set).

- ``intrinsics_report``: per-view RMS (fitted and held out), residual vectors
  over the image, and the candidate models' errors;
- ``rig_report``: per camera, residual vectors and per-view RMS after the joint
  adjustment, with baselines and rotations;
- ``depth_report``: depth error against distance before and after correction
  with the fitted polynomial (the paper's Fig. 2b);
- ``factory_report``: per-view reprojection error, factory vs ours (Fig. 2a);
- ``sync_report``: correlation against candidate offsets and the aligned signals.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from rgbde.geometry import mm_from_m
from rgbde.io.atomic import atomic_write_path


def _figure(w: float, h: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w, h), dpi=100)
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path: str | os.PathLike) -> Path:
    path = Path(path)
    fig.tight_layout()
    with atomic_write_path(path) as tmp:
        fig.savefig(tmp, format="png")
    return path


def _residual_panel(ax, residuals: list, observations: list, size: tuple[int, int], title: str, scale: float | None = None):
    pts = np.concatenate([o.image_points for o in observations]) if observations else np.zeros((0, 2))
    res = np.concatenate([np.asarray(r) for r in residuals]) if residuals else np.zeros((0, 2))
    w, h = size
    if scale is None:
        typical = float(np.percentile(np.linalg.norm(res, axis=1), 90)) if len(res) else 1.0
        scale = 0.05 * max(w, h) / max(typical, 1e-9)
    ax.quiver(pts[:, 0], pts[:, 1], res[:, 0] * scale, res[:, 1] * scale, np.linalg.norm(res, axis=1),
              angles="xy", scale_units="xy", scale=1.0, cmap="viridis", width=0.003)
    ax.set_xlim(-0.5, w - 0.5)
    ax.set_ylim(h - 0.5, -0.5)
    ax.set_aspect("equal")
    ax.set_title(f"{title}\nresidual vectors x{scale:.0f}")
    ax.set_xlabel("u [px]")
    ax.set_ylabel("v [px]")


def intrinsics_report(result, observations: list, path: str | os.PathLike, *, title: str = "") -> Path:
    """Write the intrinsics report PNG; ``result`` is an ``IntrinsicsResult``."""
    fig = _figure(15, 4.8)
    ax1, ax2, ax3 = fig.subplots(1, 3)
    n = len(result.per_view_rms_px)
    x = np.arange(n)
    ax1.bar(x - 0.2, result.per_view_rms_px, 0.4, label="fitted")
    ax1.bar(x + 0.2, result.fit.heldout_per_view_rms_px, 0.4, label="held out")
    ax1.set_xticks(x, [Path(str(v)).stem for v in result.view_names], rotation=70, fontsize=7)
    ax1.set_ylabel("RMS [px]")
    ax1.set_title(f"{title} model {result.model}: RMS {result.rms_px:.3f} px, held-out {result.heldout_rms_px:.3f} px")
    ax1.legend()
    _residual_panel(ax2, result.fit.residuals, observations, result.camera.size, "all views")
    models = list(result.candidates)
    xm = np.arange(len(models))
    ax3.bar(xm - 0.2, [result.candidates[m].rms_px for m in models], 0.4, label="fitted")
    ax3.bar(xm + 0.2, [result.candidates[m].heldout_rms_px for m in models], 0.4, label="held out")
    ax3.set_xticks(xm, [m + (" (overfits)" if result.candidates[m].overfit else "") for m in models], fontsize=8)
    ax3.set_ylabel("RMS [px]")
    ax3.set_title("distortion models")
    ax3.legend()
    return _save(fig, path)


def rig_report(rig, observations: dict, path: str | os.PathLike) -> Path:
    """Write the rig report PNG; ``rig`` is a ``RigResult``, ``observations[cam][view]``."""
    names = list(rig.cameras)
    fig = _figure(11, 4.2 * len(names))
    axes = np.atleast_2d(fig.subplots(len(names), 2))
    for row, c in zip(axes, names):
        views = list(rig.residuals[c])
        _residual_panel(row[0], [rig.residuals[c][v] for v in views], [observations[c][v] for v in views],
                        rig.cameras[c].size, f"{c}: RMS {rig.rms_px(c):.3f} px")
        per = rig.per_view_rms_px(c)
        row[1].bar(np.arange(len(per)), list(per.values()))
        row[1].set_xticks(np.arange(len(per)), [str(v) for v in per], rotation=70, fontsize=7)
        row[1].set_ylabel("RMS [px]")
        if c == rig.reference:
            row[1].set_title(f"{c} (reference): per-view RMS")
        else:
            row[1].set_title(f"{c}: baseline {mm_from_m(rig.baseline_m(c, rig.reference)):.2f} mm, "
                             f"rotation {rig.rotation_deg(c, rig.reference):.3f} deg to {rig.reference}")
    return _save(fig, path)


def depth_report(calib, path: str | os.PathLike) -> Path:
    """Write the depth-correction PNG (error vs distance, before/after) for a ``DepthCalibration``."""
    fig = _figure(12, 4.5)
    ax1, ax2 = fig.subplots(1, 2)
    corr = calib.correction
    for ax, samples, stats, name in ((ax1, calib.train, calib.train_stats, "fit views"),
                                     (ax2, calib.test, calib.test_stats, "held-out views")):
        if len(samples.z_meas_m) == 0:
            ax.set_title(f"{name}: none")
            continue
        before = mm_from_m(samples.error_m)
        after = mm_from_m(corr.apply(samples.z_meas_m) - samples.z_pred_m)
        ax.scatter(samples.z_pred_m, before, s=4, alpha=0.5, label=f"before: MAE {mm_from_m(stats['mae_before_m']):.2f} mm")
        ax.scatter(samples.z_pred_m, after, s=4, alpha=0.5, label=f"after: MAE {mm_from_m(stats['mae_after_m']):.2f} mm")
        z = np.linspace(*corr.z_range_m, 100)
        ax.plot(z, mm_from_m(corr.error_m(z)), "k-", lw=1, label=f"fitted error (degree {corr.degree})")
        ax.axhline(0, color="grey", lw=0.5)
        ax.set_xlabel("expected depth [m]")
        ax.set_ylabel("depth error [mm]")
        ax.set_title(name)
        ax.legend(fontsize=8)
    return _save(fig, path)


def factory_report(per_view: dict, path: str | os.PathLike, *, title: str = "depth -> RGB reprojection") -> Path:
    """Bar chart of per-view RMS [px] for each calibration: ``{label: {view: rms}}``."""
    fig = _figure(10, 4.5)
    ax = fig.subplots()
    labels = list(per_view)
    views = list(next(iter(per_view.values())))
    x = np.arange(len(views))
    width = 0.8 / max(len(labels), 1)
    for k, lab in enumerate(labels):
        vals = [per_view[lab][v] for v in views]
        ax.bar(x + (k - (len(labels) - 1) / 2) * width, vals, width, label=f"{lab}: mean {np.mean(vals):.2f} px")
    ax.set_xticks(x, [Path(str(v)).stem for v in views], rotation=70, fontsize=7)
    ax.set_ylabel("RMS [px]")
    ax.set_title(title)
    ax.legend()
    return _save(fig, path)


def sync_report(result, energy: np.ndarray | None, counts: np.ndarray | None, path: str | os.PathLike) -> Path:
    """Correlation vs offset, and frame-difference energy with event counts aligned by the offset."""
    fig = _figure(12, 4.2)
    ax1, ax2 = fig.subplots(1, 2)
    est = result.estimate
    if est is not None:
        ax1.plot(est.candidates, est.correlations, "o-", ms=3)
        ax1.axvline(est.delta, color="C1", label=f"estimated delta = {est.delta}")
    ax1.axvline(result.paper_delta, color="C2", ls="--", label=f"paper delta = floor(t0 fps) = {result.paper_delta}")
    ax1.set_xlabel("offset [frames]")
    ax1.set_ylabel("correlation")
    ax1.legend()
    if energy is not None and counts is not None:
        d = result.paper_delta if est is None else est.delta
        m = min(len(energy), len(counts) - d)
        if m > 0:
            def norm(a):
                a = np.asarray(a, float)
                return (a - a.mean()) / (a.std() + 1e-12)

            ax2.plot(norm(energy[:m]), label="RGB-D frame difference")
            ax2.plot(norm(counts[d:d + m]), label=f"events per interval (shifted by {d})")
            ax2.set_xlabel("RGB-D frame")
            ax2.legend()
    ax2.set_title("aligned signals (normalised)")
    return _save(fig, path)


__all__ = ["depth_report", "factory_report", "intrinsics_report", "rig_report", "sync_report"]
