"""Typed errors that name the file (or argument) and the problem."""

from __future__ import annotations

import os
import tokenize
import zipfile
import zlib


#: What ``np.load`` raises for a damaged, truncated or empty .npy / .npz file (a damaged .npy
#: header is parsed as a Python literal: SyntaxError, TokenError; a damaged .npz member fails to
#: inflate: zlib.error, or names a zip version or compression zipfile lacks: NotImplementedError).
#: ``InputError`` is a ``ValueError`` too: re-raise it before catching these.
NUMPY_READ_ERRORS = (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error, SyntaxError,
                     tokenize.TokenError, NotImplementedError)


def exception_text(exc: BaseException) -> str:
    """``str(exc)``, or the exception's class name where its message is empty."""
    return str(exc) or type(exc).__name__


class RgbdeError(Exception):
    """Base class of every error rgbde raises on purpose."""


class InputError(RgbdeError, ValueError):
    """Bad input: a file that is missing, malformed or inconsistent.

    The message always starts with the offending path (or argument name), so a
    user can see at a glance what to fix.
    """

    def __init__(self, where: str | os.PathLike, problem: str):
        self.where = str(where)
        self.problem = problem
        super().__init__(f"{self.where}: {problem}")


class ShapeError(RgbdeError, ValueError):
    """An array argument has the wrong shape; shows expected vs actual."""

    def __init__(self, name: str, expected: str, actual: tuple[int, ...]):
        self.name = name
        self.expected = expected
        self.actual = tuple(actual)
        super().__init__(f"{name}: expected shape {expected}, got {self.actual}")


class RendererUnavailable(RgbdeError, RuntimeError):
    """No OpenGL context could be created (EGL/Mesa missing)."""


def check_shape(name: str, array, expected: tuple) -> None:
    """Raise ``ShapeError`` unless ``array.shape`` matches ``expected``.

    ``expected`` holds ints or ``None`` (any size); a leading ``...`` allows any
    batch dimensions, e.g. ``(..., 3)``.
    """
    shape = tuple(array.shape)
    exp = tuple(expected)
    text = "(" + ", ".join("*" if e is Ellipsis else ("N" if e is None else str(e)) for e in exp) + ")"
    if exp and exp[0] is Ellipsis:
        tail = exp[1:]
        if len(shape) < len(tail):
            raise ShapeError(name, text, shape)
        shape_tail = shape[len(shape) - len(tail):]
    else:
        tail = exp
        shape_tail = shape
        if len(shape) != len(exp):
            raise ShapeError(name, text, shape)
    for s, e in zip(shape_tail, tail):
        if e is not None and s != e:
            raise ShapeError(name, text, shape)
