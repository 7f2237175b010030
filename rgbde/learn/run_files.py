"""The files of a training run's folder, read and written (``rgbde.learn.train`` decides when).

- ``run.json``: what the run trains, on which data (``write_run_meta``); a run found
  in the folder is continued only if it matches (``check_resumable``);
- ``last.pt``: everything needed to continue (model, optimiser, scheduler, epoch,
  best validation loss, log rows, torch RNG state, the run's description);
  ``load_last_checkpoint`` refuses a damaged, pickled or foreign one by name;
- ``rng-rankR-epochE.pt``: each rank's torch RNG state of a multi-process run
  (``rng_path``, ``save_rank_rng``, ``load_rng_state``);
- ``log.csv``: one row per epoch, the columns ``LOG_FIELDS`` (``write_log``).

Every file is written atomically; the ``.pt`` files are ``rgbde.learn.checkpoint``'s
(safetensors and JSON, no pickle).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Callable

from rgbde.errors import InputError
from rgbde.io.atomic import atomic_write_path
from rgbde.learn.checkpoint import load_checkpoint, save_checkpoint
from rgbde.learn.train_config import LEGACY_KEYS, RUNTIME_KEYS

#: The columns of ``log.csv``, in order (the row of one epoch: ``rgbde.learn.train``).
LOG_FIELDS = ("epoch", "lr", "train_loss", "val_loss", "val_trans_err_mm", "val_rot_err_deg", "epoch_seconds",
              "train_samples_per_s")


def rng_path(out: Path, rank: int, epoch: int) -> Path:
    """Where rank ``rank`` keeps its torch RNG state after ``epoch`` epochs: ``out/rng-rankR-epochE.pt``."""
    return out / f"rng-rank{rank}-epoch{epoch}.pt"


def rng_state() -> dict:
    """This process's torch RNG state, as a checkpoint holds it: ``{"torch": ByteTensor}``."""
    import torch

    return {"torch": torch.get_rng_state()}


def set_rng_state(state: dict) -> None:
    """Restore the torch RNG state that ``rng_state`` returned."""
    import torch

    torch.set_rng_state(state["torch"])


def save_rank_rng(out: Path, rank: int, epoch: int) -> None:
    """Write this rank's RNG state after ``epoch`` epochs and remove the one of two epochs before.

    Called every epoch, before ``last.pt`` is written, so a kill in between leaves a
    matching pair (the state of ``last.pt``'s epoch is still there).
    """
    save_checkpoint(rng_path(out, rank, epoch), rng_state())
    rng_path(out, rank, epoch - 2).unlink(missing_ok=True)


def write_log(path: Path, rows: list[dict]) -> None:
    """Write ``log.csv``: a header of ``LOG_FIELDS`` and one line per row (other keys of a row are left out)."""
    with atomic_write_path(path) as tmp:
        with open(tmp, "w", newline="", encoding="utf-8") as f:
            w = csv.DictWriter(f, fieldnames=LOG_FIELDS)
            w.writeheader()
            for r in rows:
                w.writerow({k: r[k] for k in LOG_FIELDS})


def write_run_meta(out: Path, run_meta: dict) -> None:
    """Create ``out`` (and its parents) and write ``run.json``: ``run_meta`` as sorted, indented JSON."""
    out.mkdir(parents=True, exist_ok=True)
    with atomic_write_path(out / "run.json") as tmp:
        tmp.write_text(json.dumps(run_meta, indent=2, sort_keys=True), encoding="utf-8")


def load_last_checkpoint(path: Path) -> dict:
    """A run's ``last.pt`` (``rgbde.learn.checkpoint``: no pickle); a damaged, pickled or foreign one is an
    ``InputError`` that says how to go on (the run is not touched)."""
    import torch

    state = load_checkpoint(path)
    if not isinstance(state, dict) or not {"run", "model"} <= set(state):
        raise InputError(path, "is not an rgbde training checkpoint (no run or model state)")
    kinds = {"run": dict, "model": dict, "optimiser": dict, "scheduler": dict, "epoch": int,
             "best_val_loss": float, "rows": list, "rng": dict}
    bad = sorted(k for k, kind in kinds.items() if not isinstance(state.get(k), kind))
    if bad or not isinstance(state["rng"].get("torch"), torch.Tensor):
        raise InputError(path, f"is not a complete rgbde training checkpoint (entries {bad or ['rng']} missing or "
                               "of the wrong type); move it away to start the run over")
    return state


def load_rng_state(path: Path) -> dict:
    """A rank's ``rng-rankR-epochE.pt`` (``rgbde.learn.checkpoint``)."""
    import torch

    state = load_checkpoint(path, what="RNG state file")
    if not isinstance(state, dict) or not isinstance(state.get("torch"), torch.Tensor):
        raise InputError(path, "is not an rgbde RNG state file (no torch generator state)")
    return state


def check_resumable(out: Path, found: dict, run_meta: dict, default_object: Callable[[], dict]) -> None:
    """Refuse to continue the run ``found`` (``last.pt``'s ``"run"``) as the run ``run_meta``: an ``InputError``
    naming ``out`` unless both train the same kind, configuration (runtime keys aside), data config, world
    size, object (``default_object()`` for checkpoints written before objects were recorded) and samples."""
    for key in ("kind", "train_config", "data_config", "world_size"):
        old, new = found[key], run_meta[key]
        if key == "train_config":
            old = {**LEGACY_KEYS, **old}
            old, new = ({k: v for k, v in c.items() if k not in RUNTIME_KEYS} for c in (old, new))
        if old != new:
            raise InputError(out, f"holds a run with a different {key} ({old!r}); use a new --out folder")
    # Checkpoints written before objects were recorded carry no "object" (they are the duck's).
    trained_on = found.get("object") or default_object()
    if trained_on != run_meta["object"]:
        raise InputError(out, f"holds a run trained for object {trained_on['name']!r}, this data shows "
                              f"{run_meta['object']['name']!r}; use a new --out folder")
    # The samples themselves (seed, size, count per folder, in order): another
    # --data list would renumber them and the run would not continue exactly.
    # Checkpoints written before this record existed carry no "datasets".
    old_sets = found.get("datasets")
    if (old_sets is not None and old_sets != run_meta["datasets"]) \
            or found.get("on_the_fly") != run_meta["on_the_fly"]:
        raise InputError(out, f"holds a run trained on other data (datasets {old_sets!r}, on the fly "
                              f"{found.get('on_the_fly')!r}; now {run_meta['datasets']!r}, "
                              f"{run_meta['on_the_fly']!r}); give the same data or a new --out folder")


__all__ = [
    "LOG_FIELDS",
    "check_resumable",
    "load_last_checkpoint",
    "load_rng_state",
    "rng_path",
    "rng_state",
    "save_rank_rng",
    "set_rng_state",
    "write_log",
    "write_run_meta",
]
