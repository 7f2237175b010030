"""The examples in the docstrings and in docs/api.md run, and give what they show.

Each module's examples run in a fresh temporary folder (they write files such as
``events.h5``) that holds ``tests/data`` (they read the Kinect samples there).
An example marked ``# doctest: +SKIP`` says why on its line.
"""

import doctest
import importlib
import os
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "rgbde"
FLAGS = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE
# Modules whose every example is skipped (each says why).
ONLY_SKIPPED = {"rgbde.recordings.aedat4"}  # a DV camera's .aedat4 recording


def modules_with_examples() -> list[str]:
    found = []
    for path in sorted(PACKAGE.rglob("*.py")):
        text = path.read_text(encoding="utf-8")
        if re.search(r"^\s*>>> ", text, flags=re.MULTILINE):
            found.append(".".join(path.relative_to(ROOT).with_suffix("").parts))
    return found


@pytest.fixture
def in_scratch_folder(tmp_path, monkeypatch):
    (tmp_path / "tests").mkdir()
    (tmp_path / "tests" / "data").symlink_to(ROOT / "tests" / "data")
    monkeypatch.chdir(tmp_path)
    return tmp_path


def test_the_modules_with_examples_are_found():
    found = modules_with_examples()
    assert {"rgbde.geometry.camera", "rgbde.io.h5_layout", "rgbde.render.renderer"} <= set(found)


@pytest.mark.parametrize("name", modules_with_examples())
def test_docstring_examples_run(name, in_scratch_folder):
    module = importlib.import_module(name)
    tests = doctest.DocTestFinder(exclude_empty=True).find(module, name, globs=dict(vars(module)))
    runner = doctest.DocTestRunner(optionflags=FLAGS)
    for test in tests:
        runner.run(test)
    result = runner.summarize(verbose=False)
    assert result.attempted > 0 or name in ONLY_SKIPPED, f"{name}: no example ran"
    assert result.failed == 0, f"{name}: {result.failed} of {result.attempted} examples failed (output above)"


def test_api_page_examples_run(in_scratch_folder):
    result = doctest.testfile(str(ROOT / "docs" / "api.md"), module_relative=False, optionflags=FLAGS,
                              globs={"__name__": "api_md"})
    assert result.attempted >= 20, result
    assert result.failed == 0, f"docs/api.md: {result.failed} of {result.attempted} examples failed (output above)"


def test_no_example_is_skipped_without_a_reason():
    """``>>> code  # why  # doctest: +SKIP``: a skipped example says why on its line."""
    bare = []
    for path in sorted(PACKAGE.rglob("*.py")):
        for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            if ">>>" in line and "doctest: +SKIP" in line and not re.search(r"#[^#]*\w[^#]*#\s*doctest: \+SKIP", line):
                bare.append(f"{path.relative_to(ROOT)}:{n}: {line.strip()}")
    assert not bare, "\n".join(bare)
