"""Plots for people: per-frame error vs object speed (paper Fig. 4), failure bars, net deltas."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from rgbde.geometry.conventions import mm_from_m


def agg_pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path: str | os.PathLike) -> Path:
    """Lay out ``fig``, write it to PNG atomically, close it; returns the path."""
    import matplotlib.pyplot as plt

    from rgbde.io.atomic import atomic_write_path

    fig.tight_layout()
    path = Path(path)
    with atomic_write_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return path


def loss_curve_plot(rows: list[dict], path: str | os.PathLike, *, title: str, loss: str = "mse") -> Path:
    """Train and validation loss per epoch (log scale) into a PNG (``rgbde train``'s ``loss.png``).

    ``rows``: ``log.csv``'s rows (``epoch``, ``train_loss``, ``val_loss``), as
    ``rgbde.learn.train.train`` passes them to ``after_epoch``; ``loss``: the
    config's loss (``mse`` or the mean error norm), for the axis label.
    """
    plt = agg_pyplot()
    fig, ax = plt.subplots(figsize=(6, 4), dpi=100)
    e = [r["epoch"] for r in rows]
    ax.plot(e, [r["train_loss"] for r in rows], "o-", label="train")
    ax.plot(e, [r["val_loss"] for r in rows], "s-", label="validation")
    ax.set_yscale("log")
    ax.set_xlabel("epoch")
    ax.set_ylabel(f"{'MSE' if loss == 'mse' else 'mean error norm'} (normalised delta)")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    return save_figure(fig, path)


def error_vs_speed_plot(results, path: str | os.PathLike, *, bin_mm: float = 5.0) -> Path:
    """Median translation and rotation error per speed bin, one line per tracker (reset every frame).

    ``results``: list of ``SequenceResult`` with ``per_frame`` runs.
    """
    plt = agg_pyplot()
    trackers = list(results[0].per_frame) if results else []
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), dpi=110)
    for t in trackers:
        speed = np.concatenate([r.speed_mm_per_frame[r.per_frame[t].kept[1:]] for r in results])
        te = mm_from_m(np.concatenate([r.per_frame[t].trans_err_m[1:] for r in results]))
        re = np.concatenate([r.per_frame[t].rot_err_deg[1:] for r in results])
        if speed.size == 0:
            continue
        edges = np.arange(0, speed.max() + bin_mm, bin_mm)
        idx = np.digitize(speed, edges) - 1
        centres, mt, mr = [], [], []
        for b in range(len(edges)):
            sel = idx == b
            if sel.sum() >= 3:
                centres.append(edges[b] + bin_mm / 2)
                mt.append(np.median(te[sel]))
                mr.append(np.median(re[sel]))
        axes[0].plot(centres, mt, marker="o", label=t)
        axes[1].plot(centres, mr, marker="o", label=t)
    axes[0].set(xlabel="object translation [mm/frame]", ylabel="translation error [mm] (median)",
                title="per-frame translation error vs speed")
    axes[1].set(xlabel="object translation [mm/frame]", ylabel="rotation error [deg] (median)",
                title="per-frame rotation error vs speed")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend()
    return save_figure(fig, path)


def failures_plot(summary: dict, path: str | os.PathLike) -> Path:
    """Grouped bars: failures per tracker at each frame rate (the paper's Table 1 as a picture)."""
    plt = agg_pyplot()
    fps_list = list(summary["frames"])
    trackers = list(summary["failures"])
    x = np.arange(len(fps_list))
    width = 0.8 / max(1, len(trackers))
    fig, ax = plt.subplots(figsize=(6, 4), dpi=110)
    for k, t in enumerate(trackers):
        vals = [summary["failures"][t][f] for f in fps_list]
        ax.bar(x + k * width - 0.4 + width / 2, vals, width, label=t)
    ax.set_xticks(x, [f"{f} fps" for f in fps_list])
    ax.set_ylabel("tracking failures")
    ax.set_title(f"failures over {summary['frames'][fps_list[0]]} frames at {fps_list[0]} fps")
    ax.legend()
    ax.grid(axis="y", alpha=0.3)
    return save_figure(fig, path)


def delta_scatter_plot(pred: np.ndarray, true: np.ndarray, errors: dict, path: str | os.PathLike, *,
                       title: str = "") -> Path:
    """Predicted vs true pose delta, one panel per component (N, 6): tx ty tz [mm], rx ry rz [deg].

    ``errors``: ``{axis: {"rmse", "zero_rmse"}}`` for the six axes in that
    order (``rgbde.learn.validate.per_axis_errors``), shown in the titles. A net
    that learned an axis puts its points on the diagonal; one that did not, on
    a horizontal band (the zero-delta predictor is the x axis).
    """
    plt = agg_pyplot()
    units = ("mm", "mm", "mm", "deg", "deg", "deg")
    fig, axes = plt.subplots(2, 3, figsize=(12, 7.5), dpi=100)
    for j, (ax, (name, e)) in enumerate(zip(axes.ravel(), errors.items())):
        lim = float(np.abs(true[:, j]).max()) * 1.05 or 1.0
        ax.scatter(true[:, j], pred[:, j], s=4, alpha=0.4)
        ax.plot([-lim, lim], [-lim, lim], color="k", lw=0.8)
        ax.set(xlim=(-lim, lim), ylim=(-lim, lim), xlabel=f"true {name} [{units[j]}]", ylabel="predicted",
               title=f"{name}: RMSE {e['rmse']:.2f} (zero delta {e['zero_rmse']:.2f})")
        ax.set_aspect("equal")
        ax.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    return save_figure(fig, path)


def error_breakdown_plot(breakdown: dict, path: str | os.PathLike, *, title: str = "") -> Path:
    """Mean errors per bin of each factor (``rgbde.learn.validate.error_breakdown`` of the four errors).

    One column per factor; the top row translation [mm], the bottom rotation
    [deg]; in each bin the network's bar beside zero delta's. Where the two
    bars meet, the net has learned nothing for those samples.
    """
    plt = agg_pyplot()
    names = list(breakdown)
    fig, axes = plt.subplots(2, len(names), figsize=(3.2 * len(names), 6.0), dpi=100, squeeze=False)
    for j, name in enumerate(names):
        rows = breakdown[name]
        x = np.arange(len(rows))
        labels = [f"{b['lo']:.3g}-{b['hi']:.3g}" for b in rows]
        for i, (err, quantity, unit) in enumerate((("trans_err_mm", "translation", "mm"),
                                                   ("rot_err_deg", "rotation", "deg"))):
            ax = axes[i, j]
            ax.bar(x - 0.2, [b[err] for b in rows], 0.4, label="network")
            ax.bar(x + 0.2, [b["zero_" + err] for b in rows], 0.4, label="zero delta", color="0.7")
            ax.set_xticks(x, labels, rotation=30, fontsize=7)
            ax.set(xlabel=name, ylabel=f"mean {quantity} error [{unit}]")
            ax.grid(axis="y", alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    if title:
        fig.suptitle(title)
    return save_figure(fig, path)


def validation_plots(result: dict, path: str | os.PathLike, *, breakdown_path: str | os.PathLike | None = None) -> None:
    """Draw a ``rgbde.learn.validate.validate(..., return_deltas=True)`` result.

    ``path``: predicted vs true delta per axis; ``breakdown_path``: the errors
    by factor (needs the result's ``"breakdown"``).
    """
    what = f"{result['kind']} net on {result['samples']} fresh samples (seed {result['seed']})"
    deltas = result["deltas"]
    delta_scatter_plot(deltas["pred"], deltas["true"], result["per_axis"], path, title=what)
    if breakdown_path is not None:
        error_breakdown_plot(result["breakdown"], breakdown_path, title=f"{what}, by factor")
