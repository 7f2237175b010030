"""Datasets of training samples as self-describing shard files, and an on-the-fly twin.

Sample ``i`` of a dataset with seed ``S`` is a pure function of ``(kind, config,
S, i)``: its generator is seeded by ``SeedSequence([S, i])``, and samples that
share a background (the event kind's groups of 10) draw it from
``SeedSequence([S, group, BACKGROUND_STREAM])``. So shard ``K`` of ``M`` (samples
``[K N // M, (K + 1) N // M)``) always holds the same bytes, whichever machine or
scheduler makes it, and the shards of one dataset need no coordinator.

Shard file ``<kind>-<K:05d>-of-<M:05d>.shard``: the magic ``RGBDESH1``, an
8-byte little-endian header length, a JSON header (sorted keys: kind, seed,
sizes, data config, the object's identity (name, diameter, mesh SHA-256; a
header without one is of the default object), array layout, per-array
statistics, SHA-256 of the payload, the generator's ``rendering`` version),
then each array C-ordered at a 64-byte aligned offset. Arrays are stacked
samples: the kind's input keys (float16) and ``label`` ((n, 6) float32).
Files are written to a temporary sibling and renamed (atomic); an existing
shard that validates is skipped, so a killed job resumes where it stopped.
Reading memory-maps the arrays.

Reading trusts nothing in the header: every array's dtype must be one of
``DTYPES`` (plain little-endian numbers: no object, void or structured
dtype), its shape, byte count and 64-byte aligned offset must agree and lie
inside the file, and arrays may not overlap, before anything is mapped. Each
array's layout entry carries the CRC32C of its bytes (``crc32c``), checked the
first time a process maps the file (``load_shard``; again only if the file
changes); a shard written before the CRCs (no ``crc32c`` entries) is checked
against its payload SHA-256 instead. A mismatch is an ``InputError`` naming the
file and the array. Any header field a reader relies on (kind, seed, sizes,
statistics, object) must have its type.

``RENDERING_VERSION`` names how the samples' images were rendered; a shard
written by another version (or, lacking the key, by version 1) is regenerated
on resume, so a finished folder holds the bytes this code makes. Folders of
different versions still read and train together: the samples follow the same
distribution.
"""

from __future__ import annotations

import hashlib
import json
import mmap
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rgbde.errors import InputError, exception_text
from rgbde.io.atomic import atomic_write_path
from rgbde.io.checksum import crc32c
from rgbde.learn import registry
from rgbde.render.renderer import RENDERING_VERSION  # recorded in shard headers

MAGIC = b"RGBDESH1"
FORMAT_VERSION = 1
ALIGN = 64
BACKGROUND_STREAM = 0x42470000  # distinguishes background seeds from sample seeds
_NAME = re.compile(r"^(?P<kind>[a-z]+)-(?P<k>\d{5})-of-(?P<m>\d{5})\.shard$")
#: The dtypes a shard may hold (``np.dtype.str``): plain little-endian numbers and booleans.
DTYPES = frozenset({"<f2", "<f4", "<f8", "|i1", "<i2", "<i4", "<i8", "|u1", "<u2", "<u4", "<u8", "|b1"})
#: Dataset fields every writer records, and what ``dataset_header`` stores them as.
_FIELD_TYPES = {"kind": str, "seed": int, "n_total": int, "shard": int, "num_shards": int, "start": int,
                "count": int, "config": dict, "stats": dict}
#: Files whose payload this process has checked: ``(path, device, inode, size, mtime_ns, ctime_ns)``.
_VERIFIED: set[tuple] = set()


# ---------------------------------------------------------------- samples


def shard_range(n: int, shard: int, num_shards: int) -> tuple[int, int]:
    """Sample indices ``[start, stop)`` of shard ``shard`` of ``num_shards`` over ``n`` samples."""
    if not (num_shards >= 1 and 0 <= shard < num_shards):
        raise InputError("shard", f"need 0 <= K < M, got {shard}/{num_shards}")
    return n * shard // num_shards, n * (shard + 1) // num_shards


class SampleMaker:
    """Makes sample ``i`` of a dataset (seeded per index); caches one background draw."""

    def __init__(self, kind: str, cfg, seed: int, ctx=None, *, object_ref: str | None = None):
        """``object_ref``: the object (``rgbde.assets.load_object`` ref; default: the duck), or ``ctx``'s.

        A pickled maker (a DataLoader worker's) carries the ref, not the
        context, and rebuilds that object's context in the worker.
        """
        from rgbde.assets import canonical_ref

        self.spec = registry.kind_spec(kind)
        self.kind = kind
        self.cfg = cfg
        self.seed = int(seed)
        self.object_ref = ctx.object_model.ref if ctx is not None else canonical_ref(object_ref)
        self._ctx = ctx
        self._generate = self.spec.load("generate")
        self._draw_background = self.spec.load("draw_background") if self.spec.draw_background else None
        self._bg_key = None
        self._bg = None

    @property
    def ctx(self):
        if self._ctx is None:
            from rgbde.learn.context import context_for

            self._ctx = context_for(self.object_ref)
        return self._ctx

    @property
    def object_identity(self) -> dict:
        """The identity of the object the samples show (``ObjectModel.identity``)."""
        return self.ctx.object_model.identity()

    def __call__(self, index: int, *, return_info: bool = False) -> dict:
        """Sample ``index``; ``return_info`` adds the generator's ``"info"`` (kinds with ``info_factors``;
        the sample itself is the same either way)."""
        rng = np.random.default_rng(np.random.SeedSequence([self.seed, int(index)]))
        extra = {"return_info": True} if return_info and self.spec.info_factors else {}
        if self._draw_background is None:
            return self._generate(rng, self.cfg, self.ctx, **extra)
        group = int(index) // self.spec.samples_per_background
        if self._bg_key != group:
            bg_rng = np.random.default_rng(np.random.SeedSequence([self.seed, group, BACKGROUND_STREAM]))
            self._bg = self._draw_background(bg_rng, self.cfg, self.ctx)
            self._bg_key = group
        return self._generate(rng, self.cfg, self.ctx, background=self._bg, **extra)

    def __getstate__(self):
        state = dict(self.__dict__)
        state.update(_ctx=None, _bg=None, _bg_key=None, _generate=None, _draw_background=None)
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._generate = self.spec.load("generate")
        self._draw_background = self.spec.load("draw_background") if self.spec.draw_background else None


# ---------------------------------------------------------------- file format


def shard_name(kind: str, shard: int, num_shards: int) -> str:
    return f"{kind}-{shard:05d}-of-{num_shards:05d}.shard"


def _pad(n: int) -> int:
    return (-n) % ALIGN


def encode_shard(header: dict, arrays: dict[str, np.ndarray]) -> bytes:
    """The bytes of a shard file (deterministic for equal inputs)."""
    layout, chunks, offset = {}, [], 0
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        if a.dtype.str not in DTYPES:
            raise ValueError(f"array {name!r}: a shard cannot hold dtype {a.dtype.str!r}; expected one of "
                             f"{sorted(DTYPES)}")
        data = a.tobytes()
        layout[name] = {"dtype": a.dtype.str, "shape": list(a.shape), "offset": offset, "nbytes": len(data),
                        "crc32c": crc32c(data)}
        chunks.append(data + b"\0" * _pad(len(data)))
        offset += len(data) + _pad(len(data))
    payload = b"".join(chunks)
    full = dict(header, format=FORMAT_VERSION, arrays=layout, sha256=hashlib.sha256(payload).hexdigest())
    text = json.dumps(full, sort_keys=True, separators=(",", ":")).encode("utf-8")
    text += b" " * _pad(len(MAGIC) + 8 + len(text))
    return MAGIC + len(text).to_bytes(8, "little") + text + payload


def read_header(path: str | os.PathLike) -> tuple[dict, int]:
    """``(header, payload_offset)`` of a shard; ``InputError`` if it is not one."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            head = f.read(16)
            if len(head) < 16 or head[:8] != MAGIC:
                raise InputError(path, "not an rgbde shard (bad magic bytes)")
            n = int.from_bytes(head[8:16], "little")
            if n > 1 << 26:
                raise InputError(path, f"corrupt shard header length {n}")
            text = f.read(n)
    except OSError as exc:
        raise InputError(path, f"cannot read shard: {exc}") from None
    if len(text) != n:
        raise InputError(path, "truncated shard header")
    try:
        header = json.loads(text.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise InputError(path, f"corrupt shard header: {exception_text(exc)}") from None
    if not isinstance(header, dict):
        raise InputError(path, f"corrupt shard header: a JSON {type(header).__name__}, expected an object")
    if header.get("format") != FORMAT_VERSION:
        raise InputError(path, f"unsupported shard format {header.get('format')!r}; expected {FORMAT_VERSION}")
    return header, 16 + n


def _is_int(x) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _check_layout(path: Path, header: dict, payload_bytes: int) -> dict:
    """The header's array layout, each entry checked against the allow-list and the ``payload_bytes`` present."""
    layout = header.get("arrays")
    if not isinstance(layout, dict):
        raise InputError(path, "shard header lacks its array layout")
    spans = []
    for name, a in layout.items():
        if not isinstance(a, dict) or not {"dtype", "shape", "offset", "nbytes"} <= set(a):
            raise InputError(path, f"shard array {name!r} has no dtype, shape, offset and nbytes")
        if not isinstance(a["dtype"], str) or a["dtype"] not in DTYPES:
            raise InputError(path, f"shard array {name!r} has dtype {a['dtype']!r}; a shard holds only "
                                   f"{', '.join(sorted(DTYPES))}")
        shape, offset, nbytes = a["shape"], a["offset"], a["nbytes"]
        if not isinstance(shape, list) or not all(_is_int(d) and d >= 0 for d in shape) or len(shape) > 32:
            raise InputError(path, f"shard array {name!r} has shape {shape!r}, not a list of sizes >= 0")
        if not (_is_int(offset) and _is_int(nbytes) and offset >= 0 and offset % ALIGN == 0):
            raise InputError(path, f"shard array {name!r} has offset {offset!r} and nbytes {nbytes!r}; expected "
                                   f"whole numbers, the offset >= 0 and a multiple of {ALIGN}")
        expected = int(np.prod(shape, dtype=object)) * np.dtype(a["dtype"]).itemsize
        if nbytes != expected:
            raise InputError(path, f"shard array {name!r} of shape {tuple(shape)} and dtype {a['dtype']} needs "
                                   f"{expected} bytes, its header says {nbytes}")
        if offset + nbytes > payload_bytes:
            raise InputError(path, f"truncated shard: array {name!r} ends at payload byte {offset + nbytes}, "
                                   f"the file holds {payload_bytes}")
        crc = a.get("crc32c")
        if crc is not None and not (_is_int(crc) and 0 <= crc < 1 << 32):
            raise InputError(path, f"shard array {name!r} has checksum {crc!r}, not a CRC32C")
        spans.append((offset, offset + nbytes, name))
    spans.sort()
    for (_, end, first), (start, _, second) in zip(spans, spans[1:]):
        if start < end:
            raise InputError(path, f"shard arrays {first!r} and {second!r} overlap")
    return layout


def _check_fields(path: Path, header: dict) -> None:
    """The dataset fields readers use have their types (a shard's header is data, not code)."""
    for key, kind in _FIELD_TYPES.items():
        value = header.get(key)
        if not isinstance(value, kind) or isinstance(value, bool):
            raise InputError(path, f"shard header field {key!r} is {value!r}, expected a {kind.__name__}")
    if not (0 <= header["shard"] < header["num_shards"] and header["count"] >= 0 and header["start"] >= 0):
        raise InputError(path, f"shard header says shard {header['shard']} of {header['num_shards']}, samples "
                               f"{header['start']} + {header['count']}")
    for name, st in header["stats"].items():
        value = st.get("max_abs") if isinstance(st, dict) else None
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise InputError(path, f"shard header statistics of {name!r} are {st!r}, expected a max_abs number")
    obj = header.get("object")
    if obj is not None and not (isinstance(obj, dict) and isinstance(obj.get("name"), str)
                                and isinstance(obj.get("mesh_sha256"), str)):
        raise InputError(path, f"shard header object {obj!r} lacks a name and mesh_sha256")


def _verify_payload(path: Path, header: dict, start: int, *, again: bool = False) -> None:
    """Check every array's CRC32C (a shard without them: the payload SHA-256), once per process per file."""
    st = path.stat()
    key = (os.path.realpath(path), st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns)
    if key in _VERIFIED and not again:
        return
    layout = header["arrays"]
    with open(path, "rb") as f:
        mapped = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) if st.st_size else b""
        try:
            with memoryview(mapped) as view:
                if all("crc32c" in a for a in layout.values()):
                    bad = [name for name, a in sorted(layout.items())
                           if crc32c(view[start + a["offset"]:start + a["offset"] + a["nbytes"]]) != a["crc32c"]]
                else:
                    bad = [] if hashlib.sha256(view[start:]).hexdigest() == header.get("sha256") else ["payload"]
        finally:
            if isinstance(mapped, mmap.mmap):
                mapped.close()
    if bad:
        raise InputError(path, f"shard checksum mismatch in {', '.join(bad)} (corrupt or partly written file); "
                               "regenerate it with rgbde dataset")
    _VERIFIED.add(key)


def _checked_header(path: Path, expect: dict | None) -> tuple[dict, int]:
    """``(header, payload_offset)`` with the layout, the dataset fields and ``expect`` checked."""
    header, start = read_header(path)
    try:
        size = path.stat().st_size
    except OSError as exc:
        raise InputError(path, f"cannot read shard: {exc}") from None
    _check_layout(path, header, size - start)
    _check_fields(path, header)
    for key, value in (expect or {}).items():
        if header.get(key) != value:
            raise InputError(path, f"shard {key} is {header.get(key)!r}, expected {value!r} (mismatched dataset)")
    return header, start


def validate_shard(path: str | os.PathLike, *, expect: dict | None = None, check_hash: bool = True) -> dict:
    """Check a shard's header, layout, size, checksums and (optionally) header fields; returns the header.

    ``expect`` maps header keys to required values (kind, seed, sizes, config);
    a mismatch is an ``InputError`` naming the field. ``check_hash``: check the
    payload's checksums now (even if this process checked them before).
    """
    path = Path(path)
    header, start = _checked_header(path, expect)
    if check_hash:
        _verify_payload(path, header, start, again=True)
    return header


def load_shard(path: str | os.PathLike, *, check_hash: bool = False) -> tuple[dict, dict[str, np.ndarray]]:
    """``(header, arrays)``; the arrays are read-only memory maps of the file.

    The header and layout are checked before mapping and the payload's
    checksums the first time this process loads the file (``check_hash``: every
    time), so a damaged shard is an ``InputError`` naming it, never a crash or a
    NaN loss.
    """
    path = Path(path)
    header, start = _checked_header(path, None)
    _verify_payload(path, header, start, again=check_hash)
    arrays = {}
    for name, a in header["arrays"].items():
        dtype, shape = np.dtype(a["dtype"]), tuple(a["shape"])
        if a["nbytes"] == 0:
            arrays[name] = np.zeros(shape, dtype)
            arrays[name].flags.writeable = False
        else:
            arrays[name] = np.memmap(path, dtype=dtype, mode="r", offset=start + a["offset"], shape=shape)
    return header, arrays


# ---------------------------------------------------------------- writing


def _stats(arrays: dict[str, np.ndarray]) -> dict:
    return {name: {"max_abs": float(np.max(np.abs(a.astype(np.float32)))) if a.size else 0.0}
            for name, a in sorted(arrays.items())}


def default_object_identity() -> dict:
    """The identity of the default object, which shards written before objects were recorded show."""
    from rgbde.assets import default_object

    return default_object().identity()


def shard_object(header: dict) -> dict:
    """The identity of the object a shard's samples show (a header without one: the default object)."""
    return header.get("object") or default_object_identity()


def dataset_header(kind: str, cfg, *, n: int, seed: int, shard: int, num_shards: int,
                   object_identity: dict | None = None) -> dict:
    start, stop = shard_range(n, shard, num_shards)
    return {
        "object": dict(object_identity or default_object_identity()),
        "kind": kind,
        "seed": int(seed),
        "n_total": int(n),
        "shard": int(shard),
        "num_shards": int(num_shards),
        "start": start,
        "count": stop - start,
        # As the JSON header stores it (tuples become lists), so an existing shard's config compares equal.
        "config": registry.config_as_stored(cfg),
        "rendering": RENDERING_VERSION,
    }


def write_shard(out_dir: str | os.PathLike, kind: str, cfg, *, n: int, seed: int, shard: int, num_shards: int,
                progress: bool = True, maker: SampleMaker | None = None,
                object_ref: str | None = None, overwrite: bool = False) -> tuple[Path, bool]:
    """Write shard ``shard`` of ``num_shards`` into ``out_dir``; returns ``(path, written)``.

    The samples show ``object_ref`` (``rgbde.assets.load_object``; default: the
    duck) or ``maker``'s object. An existing file that validates against this
    dataset, object included, is kept (``written`` is False); a damaged one, or
    one of an older rendering, is regenerated; a readable shard of another
    dataset (kind, seed, size, sharding, config or object) is an ``InputError``
    unless ``overwrite``.
    """
    from tqdm import tqdm

    spec = registry.kind_spec(kind)
    out_dir = Path(out_dir)
    path = out_dir / shard_name(kind, shard, num_shards)
    maker = maker or SampleMaker(kind, cfg, seed, object_ref=object_ref)
    header = dataset_header(kind, cfg, n=n, seed=seed, shard=shard, num_shards=num_shards,
                            object_identity=maker.object_identity)
    if path.exists():
        if not overwrite:
            _refuse_other_dataset(path, header)
        try:
            validate_shard(path, expect={k: header[k] for k in ("kind", "seed", "n_total", "shard", "num_shards",
                                                                   "config", "rendering")})
            return path, False
        except InputError:
            pass  # regenerate below
    keys = (*spec.input_keys, "label")
    columns: dict[str, list] = {k: [] for k in keys}
    for i in tqdm(range(header["start"], header["start"] + header["count"]), desc=path.name, unit="sample",
                  disable=not progress, mininterval=2.0):
        sample = maker(i)
        for k in keys:
            columns[k].append(sample[k])
    arrays = {}
    for k in keys:
        if not columns[k]:
            raise InputError("n", f"shard {shard}/{num_shards} of {n} samples is empty")
        arrays[k] = np.stack(columns[k]).astype(np.float32 if k == "label" else np.float16)
    header["stats"] = _stats(arrays)
    data = encode_shard(header, arrays)
    with atomic_write_path(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)
    return path, True


#: The header fields that say which dataset a shard belongs to (with its object).
DATASET_KEYS = ("kind", "seed", "n_total", "num_shards", "config")


def _other_dataset(path: Path, header: dict) -> str | None:
    """How the readable shard at ``path`` belongs to another dataset than ``header``'s; None if it does not.

    An unreadable or damaged file is no one's data (None): it is regenerated.
    """
    try:
        found, _ = read_header(path)
        _check_fields(path, found)
    except InputError:
        return None
    other, identity = shard_object(found), header["object"]
    if other != identity:
        return (f"holds samples of object {other['name']!r} ({other['mesh_sha256'][:12]}), not "
                f"{identity['name']!r} ({identity['mesh_sha256'][:12]})")
    diff = [f"{k} {found[k]!r}, not {header[k]!r}" if k != "config" else "another data config"
            for k in DATASET_KEYS if found.get(k) != header[k]]
    return f"holds a shard of another dataset ({'; '.join(diff)})" if diff else None


def _refuse_other_dataset(path: Path, header: dict) -> None:
    """A readable shard of another dataset is the user's data, not a broken file: refuse to replace it."""
    why = _other_dataset(path, header)
    if why:
        raise InputError(path, f"{why}; write this dataset to another --out folder, or pass --overwrite to "
                               "replace it")


def write_dataset(out_dir, kind: str, cfg, *, n: int, seed: int, shards: list[int] | None = None,
                  num_shards: int = 1, progress: bool = True, object_ref: str | None = None,
                  overwrite: bool = False) -> list[Path]:
    """Write the given shards (default: all) of a dataset of ``object_ref``, skipping valid existing ones.

    A folder that holds shards of another dataset (another kind, seed, ``n``,
    number of shards, data config or object) is refused before anything is
    written, with an ``InputError`` naming the first such file; ``overwrite``
    deletes those files instead and writes this dataset.
    """
    maker = SampleMaker(kind, cfg, seed, object_ref=object_ref)
    out_dir = Path(out_dir)
    header = dataset_header(kind, cfg, n=n, seed=seed, shard=0, num_shards=num_shards,
                            object_identity=maker.object_identity)
    existing = sorted(p for p in out_dir.iterdir() if _NAME.match(p.name)) if out_dir.is_dir() else []
    for p in existing:
        if overwrite:
            if _other_dataset(p, header):
                p.unlink()
        else:
            _refuse_other_dataset(p, header)
    out = []
    for k in (range(num_shards) if shards is None else shards):
        out.append(write_shard(out_dir, kind, cfg, n=n, seed=seed, shard=k, num_shards=num_shards,
                               progress=progress, maker=maker, overwrite=overwrite)[0])
    return out


# ---------------------------------------------------------------- reading


@dataclass
class ShardedData:
    """All shards of one dataset folder, memory-mapped."""

    kind: str
    seed: int
    n_total: int
    config: dict
    inputs: dict[str, list[np.ndarray]]
    labels: list[np.ndarray]
    offsets: np.ndarray  # (num_shards + 1,) first global index of each shard
    stats: dict
    #: What the samples are, folder by folder: ``({"seed", "n_total", "samples"}, ...)``;
    #: a resumed run compares it (folders may move, their samples may not change).
    parts: tuple = ()
    #: Identity of the object the samples show (``ObjectModel.identity``).
    object: dict | None = None

    def __len__(self) -> int:
        return int(self.offsets[-1])

    def get(self, index: int) -> dict[str, np.ndarray]:
        s = int(np.searchsorted(self.offsets, index, side="right") - 1)
        j = index - int(self.offsets[s])
        out = {k: v[s][j] for k, v in self.inputs.items()}
        out["label"] = self.labels[s][j]
        return out


def open_dataset(folder: str | os.PathLike, *, kind: str | None = None, check_hash: bool = False,
                 allow_partial: bool = False) -> ShardedData:
    """Open every shard in ``folder``; they must form one dataset (same kind, seed, size, config).

    Missing shards are an ``InputError`` unless ``allow_partial``.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(folder, "dataset folder does not exist")
    files = sorted(p for p in folder.iterdir() if _NAME.match(p.name))
    if not files:
        raise InputError(folder, "no shard files (<kind>-KKKKK-of-MMMMM.shard) in this folder")
    headers, arrays = [], []
    for p in files:
        h, a = load_shard(p, check_hash=check_hash)
        headers.append(h)
        arrays.append(a)
    first = headers[0]
    for p, h in zip(files, headers):
        for key in ("kind", "seed", "n_total", "num_shards", "config"):
            if h.get(key) != first.get(key):
                raise InputError(p, f"shard {key} {h.get(key)!r} differs from {files[0].name}'s "
                                    f"{first.get(key)!r} (mixed datasets in one folder)")
        if shard_object(h) != shard_object(first):
            raise InputError(p, f"shard shows object {shard_object(h)['name']!r}, {files[0].name} shows "
                                f"{shard_object(first)['name']!r} (mixed objects in one folder)")
        m = _NAME.match(p.name)
        if int(m["k"]) != h["shard"] or int(m["m"]) != h["num_shards"] or m["kind"] != h["kind"]:
            raise InputError(p, "file name disagrees with its header")
    if kind is not None and first["kind"] != kind:
        raise InputError(folder, f"dataset is of kind {first['kind']!r}, expected {kind!r}")
    present = {h["shard"] for h in headers}
    missing = sorted(set(range(first["num_shards"])) - present)
    if missing and not allow_partial:
        raise InputError(folder, f"missing shards {missing[:10]}{'...' if len(missing) > 10 else ''} "
                                 f"of {first['num_shards']}")
    spec = registry.kind_spec(first["kind"])
    for p, h, a in zip(files, headers, arrays):
        for k in (*spec.input_keys, "label"):
            if k not in a or a[k].shape[0] != h["count"]:
                raise InputError(p, f"shard lacks array {k!r} of {h['count']} samples")
    counts = [h["count"] for h in headers]
    stats = {}
    for k in (*spec.input_keys, "label"):
        stats[k] = {"max_abs": max(h["stats"][k]["max_abs"] for h in headers)}
    return ShardedData(
        kind=first["kind"], seed=first["seed"], n_total=first["n_total"], config=first["config"],
        inputs={k: [a[k] for a in arrays] for k in spec.input_keys},
        labels=[a["label"] for a in arrays],
        offsets=np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
        stats=stats,
        parts=({"seed": int(first["seed"]), "n_total": int(first["n_total"]), "samples": int(sum(counts))},),
        object=shard_object(first),
    )


def open_datasets(folders, *, kind: str | None = None, check_hash: bool = False) -> ShardedData:
    """Several dataset folders as one (``rgbde train --data D1 --data D2 ...``).

    Each folder is opened with ``open_dataset``; all must hold the same kind and
    data configuration, and no two may share a seed (sample ``i`` is a function
    of the seed and ``i``: they would share samples). The configurations may
    differ in the real-world effects' settings only (``registry.REALISM_OVERRIDES``'s
    keys: the hand, flicker, rolling shutter ... probabilities), so clean and
    realistic samples of one input size train together; the ``config`` is the
    first folder's. Samples are numbered folder after folder, in the order given;
    ``seed`` and ``n_total`` are the first folder's, ``stats`` the largest over all.
    """
    folders = [Path(f) for f in ([folders] if isinstance(folders, (str, os.PathLike)) else folders)]
    if not folders:
        raise InputError("--data", "no dataset folder given")
    parts = [open_dataset(f, kind=kind, check_hash=check_hash) for f in folders]
    if len(parts) == 1:
        return parts[0]
    first = parts[0]
    seen: dict[int, Path] = {}
    for f, d in zip(folders, parts):
        if d.kind != first.kind:
            raise InputError(f, f"dataset is of kind {d.kind!r}, {folders[0]} is {first.kind!r}")
        if d.object != first.object:
            raise InputError(f, f"samples of object {d.object['name']!r} ({d.object['mesh_sha256'][:12]}), "
                                f"{folders[0]} holds {first.object['name']!r} ({first.object['mesh_sha256'][:12]}): "
                                "one network is trained for one object")
        differing = sorted(k for k in set(d.config) | set(first.config) if d.config.get(k) != first.config.get(k))
        if set(differing) - set(registry.REALISM_OVERRIDES.get(first.kind, {})):
            raise InputError(f, f"data configuration differs from {folders[0]}'s in {differing} (samples of "
                                "different input size, ranges or scale cannot be trained together; only the "
                                "real-world effects' settings may differ)")
        # Sample i is a function of (kind, config, seed, i): two datasets of one
        # seed share their first samples whatever their sizes.
        if d.seed in seen:
            raise InputError(f, f"same seed {d.seed} as {seen[d.seed]}: their first samples are the same "
                                "samples and would be used twice")
        seen[d.seed] = f
    counts = np.concatenate([np.diff(d.offsets) for d in parts])
    return ShardedData(
        kind=first.kind, seed=first.seed, n_total=first.n_total, config=first.config,
        inputs={k: [a for d in parts for a in d.inputs[k]] for k in first.inputs},
        labels=[a for d in parts for a in d.labels],
        offsets=np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
        stats={k: {"max_abs": max(d.stats[k]["max_abs"] for d in parts)} for k in first.stats},
        parts=tuple(p for d in parts for p in d.parts),
        object=first.object,
    )
