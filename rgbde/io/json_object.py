"""One reader of JSON-object files (rig files, intrinsics, the paper layout's ``camera.json``).

Every problem is an ``InputError`` naming the file: missing, unreadable, not
UTF-8, not JSON (also nesting too deep for the parser, or an integer too long
to convert), or JSON whose top level is not an object.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from rgbde.errors import InputError, exception_text


def load_json_object(path: str | os.PathLike, *, missing: str = "no such file") -> dict:
    """The JSON object in ``path`` (UTF-8); ``missing``: the problem to report when there is no such file.

    >>> import tempfile, pathlib
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "a.json"
    >>> _ = p.write_text('{"fx": 600.0}')
    >>> load_json_object(p)
    {'fx': 600.0}
    >>> _ = p.write_text('[1, 2]')
    >>> load_json_object(p)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    rgbde.errors.InputError: .../a.json: must hold a JSON object, holds list
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(path, missing)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, RecursionError, ValueError) as exc:  # ValueError: JSONDecodeError, long ints
        raise InputError(path, f"not valid JSON ({exception_text(exc)})") from None
    if not isinstance(data, dict):
        raise InputError(path, f"must hold a JSON object, holds {type(data).__name__}")
    return data
