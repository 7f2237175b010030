"""One summary from the summaries of evaluations run apart (one sequence per process, core or machine).

``rgbde evaluate --json`` (or its ``OUT/results.json``) summarises the
sequences it was given (``rgbde.track.evaluate.summarise``). Evaluating ten
sequences as ten processes uses every core; ``merge_summaries`` then gives the
summary a single run over all ten would have printed: failures and frame
counts add up, mean errors are re-weighted by their frame counts (exact: each
mean is over the frames it counts), per-sequence rows are kept. Step times
cannot be merged exactly from medians; ``median_step_ms`` becomes the
frame-weighted median of the runs' medians (a benchmark of speed should time
one process anyway). ``failures_per_1000`` is added: failures per 1000
tracked frames, the rate the paper's Table 1 compares (Garon et al. on real
data: 34 / 105 / 201 at 30 / 15 / 10 fps).
"""

from __future__ import annotations

import numpy as np

from rgbde.errors import InputError

PER_FPS_MEANS = ("mean_trans_err_mm", "mean_rot_err_deg")
#: ``failures_per_1000`` counts failures per this many tracked frames (the paper's rate; not a unit conversion).
RATE_FRAMES = 1000


def _is_count(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and v >= 0


def _is_number(v) -> bool:
    return v is None or (isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v))


def _table(s: dict, key: str, ok, name: str) -> None:
    """``s[key]`` must be ``{tracker: {fps: value}}`` with ``ok(value)`` for every value."""
    table = s[key]
    if not (isinstance(table, dict) and all(isinstance(row, dict) and all(ok(v) for v in row.values())
                                            for row in table.values())):
        raise InputError(name, f"its {key!r} is not a table of tracker -> frame rate -> value")


def _validate(s, name: str) -> None:
    """The fields ``merge_summaries`` reads, with their types; anything else is an ``InputError`` naming ``name``."""
    if not isinstance(s, dict):
        raise InputError(name, "is not an `rgbde evaluate` summary (not a JSON object)")
    missing = [k for k in ("sequences", "frames", "failures", "per_sequence") if k not in s]
    if missing:
        raise InputError(name, f"is not an `rgbde evaluate` summary (no {', '.join(missing)})")
    if not (isinstance(s["sequences"], list) and all(isinstance(q, str) for q in s["sequences"])):
        raise InputError(name, "its 'sequences' is not a list of names")
    if not (isinstance(s["frames"], dict) and all(_is_count(v) for v in s["frames"].values())):
        raise InputError(name, "its 'frames' is not a table of frame rate -> frame count")
    if not isinstance(s["per_sequence"], dict):
        raise InputError(name, "its 'per_sequence' is not an object")
    _table(s, "failures", _is_count, name)
    if any(list(row) != list(s["frames"]) for row in s["failures"].values()):
        raise InputError(name, "its 'failures' rows do not have the frame rates of its 'frames'")
    for key in PER_FPS_MEANS + ("median_step_ms",):
        if key in s:
            _table(s, key, _is_number, name)
    pfe = s.get("per_frame_errors", {})
    rows = [r for t in (pfe.values() if isinstance(pfe, dict) else [None]) for r in
            (t.values() if isinstance(t, dict) else [None])]
    if not all(isinstance(r, dict) and _is_count(r.get("frames")) and _is_number(r.get("trans_err_mm"))
               and _is_number(r.get("rot_err_deg")) for r in rows):
        raise InputError(name, "its 'per_frame_errors' is not a table of tracker -> speed -> frames and errors")


def _check_same(summaries: list[dict], names: list[str]) -> tuple[list[str], list[str]]:
    """The trackers and frame rates all summaries share; another set, protocol or backend is an ``InputError``."""
    first = summaries[0]
    trackers, fps = list(first["failures"]), list(first["frames"])
    for s, name in zip(summaries[1:], names[1:]):
        for key, want, got in (("trackers", trackers, list(s["failures"])), ("frame rates", fps, list(s["frames"])),
                               ("protocol", first.get("protocol"), s.get("protocol")),
                               ("backend", first.get("backend"), s.get("backend"))):
            if want != got:
                raise InputError(name, f"its {key} {got} differ from {names[0]}'s {want}: merge evaluations "
                                       "run with the same --trackers, --fps, --protocol and --backend")
    return trackers, fps


def _weighted_mean(values: list, weights: list) -> float | None:
    pairs = [(v, w) for v, w in zip(values, weights) if v is not None and w > 0]
    if not pairs:
        return None
    v, w = np.array(pairs, dtype=np.float64).T
    return float(np.sum(v * w) / np.sum(w))


def _weighted_median(values: list, weights: list) -> float | None:
    pairs = sorted((v, w) for v, w in zip(values, weights) if v is not None and w > 0)
    if not pairs:
        return None
    v, w = np.array(pairs, dtype=np.float64).T
    return float(v[np.searchsorted(np.cumsum(w), 0.5 * w.sum())])


def merge_summaries(summaries: list[dict], names: list[str] | None = None) -> dict:
    """The summary of all sequences of ``summaries`` (``summarise``'s schema, plus ``failures_per_1000``).

    ``names``: where each summary came from, for error messages (default: its index).
    """
    names = names or [f"summary {i}" for i in range(len(summaries))]
    if not summaries:
        raise InputError("--merge", "needs at least one evaluation summary")
    for s, name in zip(summaries, names):
        _validate(s, name)
    trackers, fps_list = _check_same(summaries, names)
    seen: dict[str, str] = {}
    for s, name in zip(summaries, names):
        for seq in s["sequences"]:
            if seq in seen:
                raise InputError(name, f"sequence {seq!r} is also in {seen[seq]}: each sequence once")
            seen[seq] = name
    frames = {f: [int(s["frames"][f]) for s in summaries] for f in fps_list}
    out = {"sequences": [q for s in summaries for q in s["sequences"]],
           "frames": {f: sum(n) for f, n in frames.items()},
           "failures": {t: {f: sum(int(s["failures"][t][f]) for s in summaries) for f in fps_list}
                        for t in trackers}}
    out["failures_per_1000"] = {t: {f: (RATE_FRAMES * out["failures"][t][f] / out["frames"][f]
                                        if out["frames"][f] else None) for f in fps_list} for t in trackers}
    for key in PER_FPS_MEANS:
        out[key] = {t: {f: _weighted_mean([s.get(key, {}).get(t, {}).get(f) for s in summaries], frames[f])
                        for f in fps_list} for t in trackers}
    out["median_step_ms"] = {t: {f: _weighted_median([s.get("median_step_ms", {}).get(t, {}).get(f)
                                                      for s in summaries], frames[f])
                                 for f in fps_list} for t in trackers}
    out["per_sequence"] = {k: v for s in summaries for k, v in s["per_sequence"].items()}
    out["per_frame_errors"] = _merge_per_frame([s.get("per_frame_errors", {}) for s in summaries])
    for key in ("protocol", "backend"):
        if key in summaries[0]:
            out[key] = summaries[0][key]
    out["merged_from"] = list(names)
    return out


def _merge_per_frame(parts: list[dict]) -> dict:
    """``per_frame_errors`` of several summaries: frame counts add up, means re-weighted by them."""
    out: dict = {}
    for t in (parts[0] if parts else {}):
        out[t] = {}
        for speed in parts[0][t]:
            rows = [p[t][speed] for p in parts if t in p and speed in p[t]]
            n = [int(r["frames"]) for r in rows]
            out[t][speed] = {"frames": sum(n)} | {k: _weighted_mean([r[k] for r in rows], n)
                                                  for k in ("trans_err_mm", "rot_err_deg")}
    return out


__all__ = ["merge_summaries"]
