"""The event dtypes, defined once for the whole package.

CD (contrast detection) events: x, y in pixels (uint16), polarity p (int8: 1 = ON,
0 = OFF, as Prophesee), t in microseconds of sensor time (int64: no 35-minute int32
roll-over). Trigger events (EVT3 EXT_TRIGGER) are kept apart from CD events.
"""

import numpy as np

EVENT_DTYPE = np.dtype([('x', '<u2'), ('y', '<u2'), ('p', 'i1'), ('t', '<i8')])
"""CD event: x, y (px), p (1 ON / 0 OFF), t (us, sensor time)."""

TRIGGER_DTYPE = np.dtype([('t', '<i8'), ('channel', 'u1'), ('edge', 'u1')])
"""External trigger event: t (us), channel id (0-15), edge (1 rising / 0 falling)."""


def empty_events(n: int = 0) -> np.ndarray:
    """Return an uninitialised CD event array of length ``n``."""
    return np.empty(n, dtype=EVENT_DTYPE)


def empty_triggers(n: int = 0) -> np.ndarray:
    """Return an uninitialised trigger event array of length ``n``."""
    return np.empty(n, dtype=TRIGGER_DTYPE)
