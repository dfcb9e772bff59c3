"""Length units: the one table of unit names and their length in metres."""

from __future__ import annotations

__all__ = ["UNITS", "to_metres"]

#: Length of one unit in metres.
UNITS = {"m": 1.0, "dm": 0.1, "cm": 0.01, "mm": 0.001}


def to_metres(value, units: str):
    """``value`` (a number or a numpy array) given in ``units``, in metres.

    Raises :class:`ValueError` for a unit not in :data:`UNITS`.
    """
    try:
        scale = UNITS[units]
    except (KeyError, TypeError):
        raise ValueError(f"unknown unit {units!r} (expected one of {', '.join(UNITS)})") from None
    return value * scale
