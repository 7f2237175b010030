"""Training configurations: ``TrainConfig``, the named presets (``paper``, ``cpu``) and JSON config files.

``train_config("cpu")`` or ``train_config("configs/x.json", epochs=3)`` gives a
checked ``TrainConfig``; ``run_data_config`` the data configuration a run asks
for. ``cpu_has_native_bf16`` tells whether ``precision: "bf16"`` is fast here.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

from rgbde.errors import InputError
from rgbde.learn import registry
from rgbde.learn.losses import LOSSES


#: Training precisions: plain float32, or the forward pass under bfloat16 autocast.
PRECISIONS = ("fp32", "bf16")


#: /proc/cpuinfo flags of x86 CPUs that compute in bfloat16 natively (AVX-512 BF16, AMX).
NATIVE_BF16_FLAGS = frozenset({"avx512_bf16", "amx_bf16"})


def cpu_has_native_bf16(cpuinfo: str | None = None) -> bool | None:
    """Whether this x86 CPU computes in bfloat16 natively; None where it cannot tell (no /proc/cpuinfo, not x86).

    Without it bf16 autocast emulates: ``rgbde bench train`` on an AMD EPYC with
    AVX2 only gave 57 -> 10 (event) and 34 -> 5.2 (RGB-D) samples/s from float32
    to bf16; an Intel CPU with AMX 1.8x faster instead (docs/training.md).
    ``cpuinfo``: the text of /proc/cpuinfo (read if None).
    """
    if cpuinfo is None:
        try:
            cpuinfo = Path("/proc/cpuinfo").read_text(encoding="utf-8", errors="replace")
        except OSError:
            return None
    flags = set()
    for line in cpuinfo.splitlines():
        key, _, value = line.partition(":")
        if key.strip() == "flags":
            flags.update(value.split())
    if not flags or "sse2" not in flags:  # not an x86 flag list
        return None
    return bool(flags & NATIVE_BF16_FLAGS)


@dataclass(frozen=True)
class TrainConfig:
    """A training run. ``data_scale`` picks the data preset (input size) of the kind."""

    data_scale: str = "paper"
    input_size: int = 0  # 0: the data preset's input size
    box_width_m: float = 0.0  # event crop box [m]; 0: the dataset's (on the fly: the preset's 0.207 m)
    epochs: int = 40
    batch_size: int = 256
    lr: float = 1e-3
    lr_step_epochs: int = 8
    lr_gamma: float = 0.3
    weight_decay: float = 0.0
    val_fraction: float = 0.1  # held out of --data when no --val folder is given
    max_val_samples: int = 5000
    normalisation_samples: int = 512
    num_workers: int = 0
    threads: int = 0  # torch intra-op threads per process; 0 = torch's default
    channels_last: bool = True
    seed: int = 0
    log_every_steps: int = 50
    init_weights: str = ""  # warm start: a weights file of this kind and input size ("" = fresh init)
    mirror_prob: float = 0.0  # left-right mirror augmentation (rgbde.learn.augment), per training sample
    dihedral: bool = False  # each training sample through a random one of the square's 8 symmetries
    loss: str = "mse"  # "mse" (the papers') or "norm" (rgbde.learn.losses); validation loss too
    precise_bn_samples: int = 2048  # recompute BN statistics on this many training samples per epoch (0: off)
    precision: str = "fp32"  # "fp32", or "bf16": the training forward pass under bfloat16 autocast
    dropout: float | None = None  # None: the network's own (the papers' 0.3); else every dropout layer's p

    def __post_init__(self):
        for name in ("epochs", "lr_step_epochs"):
            if int(getattr(self, name)) < 1:
                raise InputError(name, f"must be >= 1, got {getattr(self, name)}")
        if self.batch_size < 2:  # batch norm needs two samples per batch in training
            raise InputError("batch_size", f"must be >= 2 (batch norm), got {self.batch_size}")
        for name in ("num_workers", "threads", "max_val_samples", "normalisation_samples", "precise_bn_samples"):
            if getattr(self, name) < 0:
                raise InputError(name, f"must be >= 0, got {getattr(self, name)}")
        if not self.lr > 0:
            raise InputError("lr", f"must be > 0, got {self.lr}")
        if not 0.0 <= self.mirror_prob <= 1.0:
            raise InputError("mirror_prob", f"must lie in [0, 1], got {self.mirror_prob}")
        if self.dihedral and self.mirror_prob > 0:
            raise InputError("dihedral", "already includes the mirror; set mirror_prob to 0")
        if self.loss not in LOSSES:
            raise InputError("loss", f"must be one of {sorted(LOSSES)}, got {self.loss!r}")
        if self.precision not in PRECISIONS:
            raise InputError("precision", f"must be one of {sorted(PRECISIONS)}, got {self.precision!r}")
        if self.dropout is not None and not 0.0 <= self.dropout < 1.0:
            raise InputError("dropout", f"must lie in [0, 1) or be null, got {self.dropout}")
        if not 0.0 <= self.val_fraction < 1.0:
            raise InputError("val_fraction", f"must lie in [0, 1), got {self.val_fraction}")


#: Values of config keys added after a run was started: a stored run without
#: them ran with these (so it resumes as it began).
LEGACY_KEYS = {"box_width_m": 0.0, "init_weights": "", "mirror_prob": 0.0, "precise_bn_samples": 0,
               "precision": "fp32", "dropout": None, "dihedral": False, "loss": "mse"}


#: Config keys a resumed run may change: speed only, or ``epochs`` (the first E
#: epochs do not depend on how many follow, so a finished run can be extended).
RUNTIME_KEYS = frozenset({"num_workers", "threads", "log_every_steps", "epochs"})


#: The two named configurations. ``cpu`` is sized by measurement on a 2-core
#: machine (docs/training.md): 100 x 100 event tensors, batch 64 (more updates
#: per sample seen), 6 epochs with the lr cut by 0.3 every 2 (the paper's
#: 40/8 schedule compressed to what an hour of two shared cores allows).
TRAIN_PRESETS: dict[str, dict] = {
    "paper": {},
    "cpu": {"data_scale": "cpu", "epochs": 6, "batch_size": 64, "lr_step_epochs": 2, "max_val_samples": 2000},
}


def train_config(name_or_path: str | os.PathLike, **overrides) -> TrainConfig:
    """``paper``, ``cpu`` or a JSON file ``{"base": "paper"|"cpu", key: value, ...}``.

    Unknown keys (in the file or in ``overrides``) are an ``InputError`` listing the valid ones.
    """
    text = str(name_or_path)
    if text in TRAIN_PRESETS:
        values = dict(TRAIN_PRESETS[text])
        where = f"config {text}"
    else:
        path = Path(text)
        if not path.is_file():
            raise InputError(path, f"no such config file (named configs: {sorted(TRAIN_PRESETS)})")
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except json.JSONDecodeError as exc:
            raise InputError(path, f"not valid JSON: {exc}") from None
        except UnicodeDecodeError:
            raise InputError(path, "is not a text file (expected a JSON training config)") from None
        if not isinstance(data, dict):
            raise InputError(path, "expected a JSON object of config keys")
        base = data.pop("base", "paper")
        if base not in TRAIN_PRESETS:
            raise InputError(path, f"unknown base {base!r}; expected one of {sorted(TRAIN_PRESETS)}")
        values = {**TRAIN_PRESETS[base], **data}
        where = str(path)
    values.update(overrides)
    return registry.config_from_dict(TrainConfig, values, where=where)


def run_data_config(kind: str, cfg: TrainConfig):
    """The data configuration a training config asks for (the preset, with ``input_size``, ``box_width_m`` if set)."""
    extra = {"input_size": cfg.input_size} if cfg.input_size else {}
    if cfg.box_width_m:
        if kind != "event":
            raise InputError("box_width_m", f"sets the event crop box; the {kind} net crops the object's diameter")
        extra["box_width_m"] = float(cfg.box_width_m)
    return registry.data_config(kind, cfg.data_scale, **extra)


__all__ = ["LEGACY_KEYS", "NATIVE_BF16_FLAGS", "PRECISIONS", "RUNTIME_KEYS", "TRAIN_PRESETS", "TrainConfig",
           "cpu_has_native_bf16", "run_data_config", "train_config"]
