"""Held-out check of trained weights on fresh samples (``rgbde validate event|frame``).

``N`` new samples are generated with the given seed and the data configuration
stored in the weights (so the check sees exactly the training distribution,
never the training samples: those come from the dataset's own seed). Reported:
mean translation error [mm] and rotation error [deg] of the predicted deltas,
beside those of the zero-delta predictor (predicting "no motion"), whose
errors are the mean magnitudes of the true deltas. Per axis (``per_axis``):
the RMS error of each delta component (translation in mm, rotation-vector
component in degrees) beside the RMS of the true component, which shows which
degrees of freedom a net has learned (from events alone, depth and the two
out-of-plane rotations are the hard ones). With ``breakdown`` the errors are
also binned by quartiles of what made each sample (``error_breakdown``): the
true translation and rotation magnitudes, and the generator's own factors
(event samples: distance, contrast threshold, ambient ratio, renders), which
shows where in the training distribution a net is weak.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np

from rgbde.errors import InputError
from rgbde.learn import registry


AXES = ("tx", "ty", "tz", "rx", "ry", "rz")


def delta_components(label: np.ndarray, spec) -> np.ndarray:
    """Normalised deltas (N, 6) -> components in people's units (N, 6): mm, mm, mm, deg, deg, deg."""
    from rgbde.geometry.conventions import deg_from_rad, mm_from_m

    label = np.asarray(label, dtype=np.float64)
    return np.concatenate([mm_from_m(label[:, :3] * spec.trans_range_m),
                           deg_from_rad(label[:, 3:] * spec.rot_range_rad)], axis=1)


def per_axis_errors(pred: np.ndarray, label: np.ndarray, spec) -> dict:
    """``{axis: {"rmse": .., "zero_rmse": .., "corr": ..}}`` for the six delta components (mm / deg)."""
    p, g = delta_components(pred, spec), delta_components(label, spec)
    out = {}
    for j, name in enumerate(AXES):
        corr = np.corrcoef(p[:, j], g[:, j])[0, 1] if len(g) > 1 and p[:, j].std() > 0 else 0.0
        out[name] = {"rmse": float(np.sqrt(np.mean((p[:, j] - g[:, j]) ** 2))),
                     "zero_rmse": float(np.sqrt(np.mean(g[:, j] ** 2))),
                     "corr": float(corr)}
    return out


def error_breakdown(errors: dict[str, np.ndarray], factors: dict[str, np.ndarray], bins: int = 4) -> dict:
    """Mean errors per quantile bin of each factor.

    ``errors``: name -> (N,) per-sample error (e.g. ``trans_err_mm``); ``factors``:
    name -> (N,) value per sample. Returns ``{factor: [{"lo", "hi", "n", <error
    name>: mean, ...}, ...]}``, bins in increasing order of the factor, ``lo`` and
    ``hi`` the smallest and largest value in the bin. Bin edges are the factor's
    quantiles, a value on an edge going to the bin above; tied quantiles
    (integer factors) make one edge, so there may be fewer than ``bins``.
    """
    out = {}
    for name, values in factors.items():
        values = np.asarray(values, dtype=np.float64)
        inner = np.unique(np.quantile(values, np.linspace(0, 1, bins + 1)[1:-1]))
        which = np.searchsorted(inner, values, side="right")
        rows = []
        for k in np.unique(which):
            m = which == k
            row = {"lo": float(values[m].min()), "hi": float(values[m].max()), "n": int(m.sum())}
            row.update({e: float(np.asarray(v)[m].mean()) for e, v in errors.items()})
            rows.append(row)
        out[name] = rows
    return out


def breakdown_plot_path(plot: str | os.PathLike) -> Path:
    """Where ``rgbde validate --plot PNG --breakdown`` draws the breakdown: ``<PNG stem>_breakdown.png``."""
    plot = Path(plot)
    return plot.with_name(plot.stem + "_breakdown.png")


def validate(kind: str, *, samples: int, seed: int, weights: str | os.PathLike | None = None,
             batch_size: int = 32, progress: bool = True, return_deltas: bool = False,
             breakdown: bool = False, object_ref: str | None = None, realism: str = "stored") -> dict:
    """Errors of ``weights`` (default: the shipped ones) and of zero-delta on fresh samples.

    The samples show ``object_ref`` (``rgbde.assets.load_object``; default: the
    duck), which must be the object the weights were trained for
    (``rgbde.learn.weights.check_object``).

    Returns a dict with ``trans_err_mm``, ``rot_err_deg``, ``zero_trans_err_mm``,
    ``zero_rot_err_deg`` (means over the samples), medians, ``per_axis``
    (``per_axis_errors``), ``samples``, ``seed``, ``kind``, ``weights`` and
    ``test_time`` (the weights' test-time mode, ``rgbde.learn.test_time``).
    ``return_deltas``: also ``"deltas"``, ``{"pred": (N, 6), "true": (N, 6)}``
    float64 delta components [mm, deg] (numpy arrays, not JSON: pop them
    before printing); ``rgbde.viz.plots.validation_plots`` draws them.
    ``breakdown``: also ``"breakdown"``, ``error_breakdown`` of the four errors by
    ``translation_mm`` and ``rotation_deg`` (true magnitudes) and the kind's
    ``info_factors``. The samples are the same with or without it.
    ``realism``: ``"stored"`` draws the samples with the weights' own data
    config; ``"real"`` with the real-world effects of
    ``registry.REALISM_OVERRIDES`` on top of it (the held-out check for
    hand-held recordings); ``"clean"`` with those effects off, whatever the
    weights were trained on (so weights trained with and without them compare).
    """
    import torch
    from tqdm import tqdm

    from rgbde.learn.metrics import delta_errors
    from rgbde.learn.shards import SampleMaker
    from rgbde.learn.weights import check_object, load_weights, shipped_path

    spec = registry.kind_spec(kind)
    path = shipped_path(kind) if weights is None else weights
    model, meta = load_weights(path, kind=kind)
    if realism not in ("stored", "clean", "real"):
        raise InputError("--realism", f"expected stored, clean or real, got {realism!r}")
    stored = dict(meta["data_config"])
    effects = registry.REALISM_OVERRIDES[kind]
    if realism == "real":
        stored.update(effects)
    elif realism == "clean":
        fields = {f.name: f.default for f in dataclasses.fields(spec.load("config_class"))}
        stored.update({k: fields[k] for k in effects})
    cfg = registry.config_from_dict(spec.load("config_class"), stored, where=f"{path} data_config")
    maker = SampleMaker(kind, cfg, seed, object_ref=object_ref)
    check_object(meta, maker.ctx.object_model, path)
    preds, labels, infos = [], [], []
    pending = []

    def flush():
        inputs = [torch.from_numpy(np.stack([s[k] for s in pending]).astype(np.float32)) for k in spec.input_keys]
        with torch.no_grad():
            preds.append(model(*inputs).numpy())
        labels.append(np.stack([s["label"] for s in pending]))
        pending.clear()

    for i in tqdm(range(int(samples)), desc=f"validate {kind}", unit="sample", disable=not progress,
                  mininterval=2.0):
        sample = maker(i, return_info=breakdown)
        infos.append(sample.pop("info", {}))
        pending.append(sample)
        if len(pending) == batch_size:
            flush()
    if pending:
        flush()
    pred, label = np.concatenate(preds), np.concatenate(labels)
    t_mm, r_deg = delta_errors(pred, label, spec.trans_range_m, spec.rot_range_rad)
    z_mm, z_deg = delta_errors(np.zeros_like(label), label, spec.trans_range_m, spec.rot_range_rad)
    per_axis = per_axis_errors(pred, label, spec)
    result = {
        "kind": kind,
        "realism": realism,
        "weights": str(path),
        "test_time": meta.get("test_time", "none"),
        "object": maker.ctx.object_model.name,
        "samples": int(samples),
        "seed": int(seed),
        "trans_err_mm": float(t_mm.mean()),
        "rot_err_deg": float(r_deg.mean()),
        "zero_trans_err_mm": float(z_mm.mean()),
        "zero_rot_err_deg": float(z_deg.mean()),
        "median_trans_err_mm": float(np.median(t_mm)),
        "median_rot_err_deg": float(np.median(r_deg)),
        "trans_reduction": float(1.0 - t_mm.mean() / z_mm.mean()),
        "rot_reduction": float(1.0 - r_deg.mean() / z_deg.mean()),
        "per_axis": per_axis,
    }
    if breakdown:
        true = delta_components(label, spec)  # mm, deg: norms are the magnitudes
        factors = {"translation_mm": np.linalg.norm(true[:, :3], axis=1),
                   "rotation_deg": np.linalg.norm(true[:, 3:], axis=1)}
        factors.update({f: np.array([info[f] for info in infos], dtype=np.float64) for f in spec.info_factors})
        result["breakdown"] = error_breakdown({"trans_err_mm": t_mm, "rot_err_deg": r_deg, "zero_trans_err_mm": z_mm,
                                               "zero_rot_err_deg": z_deg}, factors)
    if return_deltas:
        result["deltas"] = {"pred": delta_components(pred, spec), "true": delta_components(label, spec)}
    return result
