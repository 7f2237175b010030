"""Shard files: deterministic bytes, independence of the split, resume after a kill, bad shards."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from rgbde.errors import InputError
from rgbde.learn import event_samples as es
from rgbde.learn import registry, shards

CFG = es.EventDataConfig(input_size=48, max_renders=8)
ROOT = Path(__file__).resolve().parents[1]


def _write(folder, n=6, num_shards=2, seed=5, which=None):
    return shards.write_dataset(folder, "event", CFG, n=n, seed=seed, num_shards=num_shards, shards=which,
                                progress=False)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    folder = tmp_path_factory.mktemp("ref")
    _write(folder)
    return folder


def test_same_seed_same_bytes(reference, tmp_path):
    _write(tmp_path, which=[1])
    _write(tmp_path, which=[0])
    for name in ("event-00000-of-00002.shard", "event-00001-of-00002.shard"):
        assert (tmp_path / name).read_bytes() == (reference / name).read_bytes()


def test_samples_do_not_depend_on_the_split(reference, tmp_path):
    _write(tmp_path, num_shards=3)
    a, b = shards.open_dataset(reference, check_hash=True), shards.open_dataset(tmp_path, check_hash=True)
    assert len(a) == len(b) == 6
    for i in range(6):
        np.testing.assert_array_equal(a.get(i)["spikes"], b.get(i)["spikes"])
        np.testing.assert_array_equal(a.get(i)["label"], b.get(i)["label"])
    s = a.get(0)["spikes"]
    assert s.dtype == np.float16 and s.shape == (9, 48, 48)
    assert a.stats["spikes"]["max_abs"] >= float(np.abs(s.astype(np.float32)).max())


def test_existing_valid_shards_are_skipped_and_bad_ones_redone(reference, tmp_path):
    _write(tmp_path, which=[0])
    good = tmp_path / "event-00000-of-00002.shard"
    stamp = good.stat().st_mtime_ns
    bad = tmp_path / "event-00001-of-00002.shard"
    bad.write_bytes((reference / bad.name).read_bytes()[:-100])  # a truncated leftover
    _write(tmp_path)
    assert good.stat().st_mtime_ns == stamp
    assert bad.read_bytes() == (reference / bad.name).read_bytes()


def _as_rendering_version_1(path):
    """Rewrite a shard as an older rgbde wrote it: same arrays, no ``rendering`` key."""
    header, arrays = shards.load_shard(path)
    header = {k: v for k, v in header.items() if k not in ("rendering", "arrays", "sha256", "format")}
    path.write_bytes(shards.encode_shard(header, {k: np.array(v) for k, v in arrays.items()}))


def test_shards_of_an_older_rendering_are_redone_on_resume(reference, tmp_path):
    _write(tmp_path, which=[0])
    old = tmp_path / "event-00000-of-00002.shard"
    _as_rendering_version_1(old)
    assert "rendering" not in shards.read_header(old)[0]
    _write(tmp_path)
    assert old.read_bytes() == (reference / old.name).read_bytes()
    assert shards.read_header(old)[0]["rendering"] == shards.RENDERING_VERSION


def test_folders_of_different_renderings_train_together(reference, tmp_path):
    _write(tmp_path, seed=6)
    for p in tmp_path.glob("*.shard"):
        _as_rendering_version_1(p)
    both = shards.open_datasets([reference, tmp_path], kind="event", check_hash=True)
    assert len(both) == 12

def test_existing_frame_shards_are_skipped(tmp_path):
    """The RGB-D config holds tuples (ranges), which the JSON header stores as lists: still a match."""
    from rgbde.learn import frame_samples as fs

    cfg = fs.FrameDataConfig(input_size=32)
    assert any(isinstance(v, tuple) for v in vars(cfg).values())
    path, written = shards.write_shard(tmp_path, "frame", cfg, n=2, seed=1, shard=0, num_shards=1, progress=False)
    assert written
    stamp = path.stat().st_mtime_ns
    again, written = shards.write_shard(tmp_path, "frame", cfg, n=2, seed=1, shard=0, num_shards=1, progress=False)
    assert again == path and not written and path.stat().st_mtime_ns == stamp
    # The header holds the config in its stored (JSON) form, the one training compares against.
    stored = shards.read_header(path)[0]["config"]
    assert stored == registry.config_as_stored(cfg) != registry.config_to_dict(cfg)
    assert stored["radius_range_m"] == list(cfg.radius_range_m)
    # Another config is still a mismatch: the user's data, refused unless overwrite.
    other = fs.FrameDataConfig(input_size=32, radius_range_m=(0.5, 1.0))
    with pytest.raises(InputError, match="another dataset .another data config.*--overwrite"):
        shards.write_shard(tmp_path, "frame", other, n=2, seed=1, shard=0, num_shards=1, progress=False)
    assert path.stat().st_mtime_ns == stamp
    _, written = shards.write_shard(tmp_path, "frame", other, n=2, seed=1, shard=0, num_shards=1, progress=False,
                                    overwrite=True)
    assert written


def test_a_killed_job_resumes_to_the_same_files(reference, tmp_path):
    code = ("import sys; from rgbde.cli import cmd_dataset; from rgbde.learn import event_samples as es, registry; "
            "registry.DATA_PRESETS['event']['tiny'] = {'input_size': 48, 'max_renders': 8}; "
            "import argparse; p = argparse.ArgumentParser(); s = p.add_subparsers(); cmd_dataset.register(s); "
            "a = p.parse_args(sys.argv[1:]); sys.exit(a.func(a))")
    args = [sys.executable, "-c", code, "dataset", "event", "--n", "6", "--seed", "5", "--shard", "all/2",
            "--config", "tiny", "--out", str(tmp_path), "--no-progress"]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen(args, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    first = tmp_path / "event-00000-of-00002.shard"
    deadline = time.time() + 120
    while not first.exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)  # mid-way through shard 1 (or just after)
    proc.wait()
    assert first.exists()
    subprocess.run(args, env=env, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == ["event-00000-of-00002.shard", "event-00001-of-00002.shard"]  # no temporaries left
    for name in names:
        assert (tmp_path / name).read_bytes() == (reference / name).read_bytes()


def test_corrupt_shard_is_a_clear_error(reference, tmp_path):
    data = bytearray((reference / "event-00000-of-00002.shard").read_bytes())
    data[-10] ^= 0xFF
    path = tmp_path / "event-00000-of-00002.shard"
    path.write_bytes(bytes(data))
    with pytest.raises(InputError, match="checksum"):
        shards.validate_shard(path)
    path.write_bytes(b"hello world, not a shard at all")
    with pytest.raises(InputError, match="magic"):
        shards.validate_shard(path)
    path.write_bytes(bytes(data[:200]))
    with pytest.raises(InputError):
        shards.open_dataset(tmp_path)


def test_mismatched_and_missing_shards_are_clear_errors(reference, tmp_path):
    (tmp_path / "event-00000-of-00002.shard").write_bytes((reference / "event-00000-of-00002.shard").read_bytes())
    with pytest.raises(InputError, match="missing shards"):
        shards.open_dataset(tmp_path)
    assert len(shards.open_dataset(tmp_path, allow_partial=True)) == 3
    with pytest.raises(InputError, match="another dataset .seed 5, not 6"):  # refused before anything is written
        _write(tmp_path, seed=6, which=[1])
    assert not (tmp_path / "event-00001-of-00002.shard").exists()
    # Another dataset's shard in the same folder (written alone, as an array job's shard would be).
    shards.write_shard(tmp_path, "event", CFG, n=6, seed=6, shard=1, num_shards=2, progress=False)
    with pytest.raises(InputError, match="seed"):
        shards.open_dataset(tmp_path)
    with pytest.raises(InputError, match="kind"):
        shards.open_dataset(reference, kind="frame")
    with pytest.raises(InputError, match="expected"):
        shards.validate_shard(reference / "event-00000-of-00002.shard", expect={"seed": 99})


def test_several_folders_train_as_one_dataset(reference, tmp_path):
    other = tmp_path / "other"
    _write(other, n=4, seed=7)
    both = shards.open_datasets([reference, other])
    a, b = shards.open_dataset(reference), shards.open_dataset(other)
    assert len(both) == len(a) + len(b) == 10
    for i in range(10):
        want = a.get(i) if i < len(a) else b.get(i - len(a))
        np.testing.assert_array_equal(both.get(i)["spikes"], want["spikes"])
        np.testing.assert_array_equal(both.get(i)["label"], want["label"])
    assert both.stats["spikes"]["max_abs"] == max(a.stats["spikes"]["max_abs"], b.stats["spikes"]["max_abs"])
    assert len(shards.open_datasets([reference])) == 6


def test_clean_and_realistic_folders_train_together(reference, tmp_path):
    """Configurations that differ only in the real-world effects' settings mix; the first folder's config
    is the mix's, and each sample reads back as its own folder wrote it."""
    import dataclasses

    from rgbde.learn import registry

    real_cfg = dataclasses.replace(CFG, **registry.REALISM_OVERRIDES["event"])
    real = tmp_path / "real"
    shards.write_dataset(real, "event", real_cfg, n=2, seed=9, num_shards=1, progress=False)
    both = shards.open_datasets([reference, real])
    assert both.config == shards.open_dataset(reference).config != shards.open_dataset(real).config
    assert len(both) == 8
    np.testing.assert_array_equal(both.get(7)["spikes"], shards.open_dataset(real).get(1)["spikes"])
    # A realism setting and the input size at once: refused, naming the field that may not differ.
    wide_real = tmp_path / "wide_real"
    shards.write_dataset(wide_real, "event", dataclasses.replace(real_cfg, input_size=32), n=2, seed=10,
                         num_shards=1, progress=False)
    with pytest.raises(InputError, match="input_size") as err:
        shards.open_datasets([reference, wide_real])
    assert str(wide_real) in str(err.value)


def test_folders_that_cannot_train_together_are_clear_errors(reference, tmp_path):
    copy = tmp_path / "copy"
    _write(copy, n=4)  # the reference's seed, fewer samples: its first four samples again
    np.testing.assert_array_equal(shards.open_dataset(copy).get(0)["spikes"],
                                  shards.open_dataset(reference).get(0)["spikes"])
    with pytest.raises(InputError, match="used twice"):
        shards.open_datasets([reference, copy])
    wide = tmp_path / "wide"
    shards.write_dataset(wide, "event", es.EventDataConfig(input_size=32, max_renders=8), n=2, seed=8,
                         num_shards=1, progress=False)
    with pytest.raises(InputError, match="configuration differs") as err:
        shards.open_datasets([reference, wide])
    assert str(wide) in str(err.value)
    with pytest.raises(InputError, match="no dataset"):
        shards.open_datasets([])


def test_shard_ranges_cover_everything():
    for n, m in ((10, 3), (7, 7), (100, 8)):
        ranges = [shards.shard_range(n, k, m) for k in range(m)]
        assert ranges[0][0] == 0 and ranges[-1][1] == n
        assert all(a[1] == b[0] for a, b in zip(ranges, ranges[1:]))
    with pytest.raises(InputError):
        shards.shard_range(10, 3, 3)


@pytest.mark.parametrize("kind, cfg", [("event", CFG), ("frame", None)])
def test_sample_info_leaves_the_sample_unchanged(kind, cfg):
    from rgbde.learn import frame_samples as fs

    cfg = cfg if cfg is not None else fs.FrameDataConfig(input_size=32)
    maker = shards.SampleMaker(kind, cfg, seed=4)
    plain, with_info = maker(3), maker(3, return_info=True)
    info = with_info.pop("info", None)
    assert set(plain) == set(with_info)
    for key in plain:
        np.testing.assert_array_equal(plain[key], with_info[key])
    factors = registry.kind_spec(kind).info_factors
    if factors:  # event: the draw's own numbers, within the paper's ranges
        assert set(factors) <= set(info) and 0.45 <= info["distance_m"] <= 0.8 and 0 <= info["ambient"] <= 1
    else:  # frame: no info to give
        assert info is None
