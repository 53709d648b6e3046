"""Vectorised input checks shared by the emt modules (private).

Every check raises ``ValueError`` naming the parameter, the first offending value and the allowed range;
nothing is clipped.
"""

from __future__ import annotations

import numpy as np

from emt.grains import Grain


def as_float_array(name: str, value) -> np.ndarray:
    """``value`` as a float ndarray; raises ``ValueError`` if it is not finite everywhere."""
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)):
        bad = arr[~np.isfinite(arr)].ravel()[0]
        raise ValueError(f"{name} = {float(bad)!r} is not finite")
    return arr


def check_interval(name: str, value, low: float, high: float, *, closed_low: bool = False,
                   closed_high: bool = False) -> np.ndarray:
    """Check that every element of ``value`` lies in the interval (low, high) (ends as requested)."""
    arr = np.asarray(value, dtype=float)
    if arr.size:
        # fast path: two reductions, no temporaries; NaN propagates through min/max and fails both tests
        lo, hi = arr.min(), arr.max()
        ok_lo = lo >= low if closed_low else lo > low
        ok_hi = hi <= high if closed_high else hi < high
        if ok_lo and ok_hi and np.isfinite(lo) and np.isfinite(hi):
            return arr
    arr = as_float_array(name, arr)
    ok_low = arr >= low if closed_low else arr > low
    ok_high = arr <= high if closed_high else arr < high
    ok = ok_low & ok_high
    if not np.all(ok):
        bad = arr[~ok].ravel()[0]
        lb = "[" if closed_low else "("
        hb = "]" if closed_high else ")"
        raise ValueError(f"{name} = {float(bad)!r} is outside the allowed range {lb}{low}, {high}{hb}")
    return arr


def check_pressure(pressure) -> np.ndarray:
    """Mean stress, compression positive [Pa]: must be >= 0."""
    return check_interval("pressure", pressure, 0.0, np.inf, closed_low=True)


def check_solid_fraction(solid_fraction) -> np.ndarray:
    """Solid fraction [-]: must lie in the open interval (0, 1)."""
    return check_interval("solid_fraction", solid_fraction, 0.0, 1.0)


def check_coordination(coordination, low: float = 0.0) -> np.ndarray:
    """Mean coordination number [-]: must be > ``low``."""
    return check_interval("coordination", coordination, low, np.inf)


def check_grain(grain) -> Grain:
    if not isinstance(grain, Grain):
        raise ValueError(f"grain = {grain!r} must be an emt.Grain")
    return grain


def scalar_or_array(arr: np.ndarray):
    """Return a 0-d array as a numpy scalar, otherwise the array itself."""
    arr = np.asarray(arr)
    return arr[()] if arr.ndim == 0 else arr
