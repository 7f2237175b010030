"""Events: the one event container (a structured array x, y, t [us], p)."""

from rgbde.events.array import EVENT_DTYPE, make_events, validate_events

__all__ = ["EVENT_DTYPE", "make_events", "validate_events"]
