"""The event container used everywhere: a structured numpy array.

Fields: ``x`` (uint16, column), ``y`` (uint16, row), ``t`` (int64, microseconds),
``p`` (int8, +1 for a brightness increase, -1 for a decrease). Arrays are sorted
by ``t`` (non-decreasing).
"""

from __future__ import annotations

import numpy as np

from rgbde.errors import InputError

EVENT_DTYPE = np.dtype([("x", "<u2"), ("y", "<u2"), ("t", "<i8"), ("p", "i1")])


def make_events(x, y, t, p) -> np.ndarray:
    """Build an event array from columns; ``p`` > 0 means positive polarity."""
    x = np.asarray(x)
    n = x.shape[0]
    ev = np.empty(n, dtype=EVENT_DTYPE)
    ev["x"] = x
    ev["y"] = y
    ev["t"] = t
    ev["p"] = np.where(np.asarray(p) > 0, 1, -1)
    return ev


def validate_events(events: np.ndarray, where: str, *, width: int | None = None, height: int | None = None) -> np.ndarray:
    """Check an event array: dtype fields, sorted timestamps, inside the sensor.

    Returns the events (converted to ``EVENT_DTYPE`` if needed); raises
    ``InputError`` naming ``where`` and the first offending event.
    """
    events = np.asarray(events)
    if events.dtype.names is None or not {"x", "y", "t", "p"} <= set(events.dtype.names):
        raise InputError(where, f"events need fields x, y, t, p; got dtype {events.dtype}")
    if events.ndim != 1:
        raise InputError(where, f"events must be a 1-D structured array, got shape {events.shape}")
    if events.dtype != EVENT_DTYPE:
        events = make_events(events["x"], events["y"], events["t"], events["p"])
    bad_p = np.flatnonzero((events["p"] != 1) & (events["p"] != -1))
    if bad_p.size:
        i = int(bad_p[0])
        raise InputError(where, f"event {i} has polarity {events['p'][i]}; expected +1 or -1")
    t = events["t"]
    if t.size > 1:
        bad = np.flatnonzero(np.diff(t) < 0)
        if bad.size:
            i = int(bad[0]) + 1
            raise InputError(where, f"event timestamps are not sorted: event {i} has t = {t[i]} us < {t[i - 1]} us")
    if width is not None and events.size and events["x"].max() >= width:
        i = int(np.argmax(events["x"] >= width))
        raise InputError(where, f"event {i} has x = {events['x'][i]} outside the sensor width {width}")
    if height is not None and events.size and events["y"].max() >= height:
        i = int(np.argmax(events["y"] >= height))
        raise InputError(where, f"event {i} has y = {events['y'][i]} outside the sensor height {height}")
    return events
