"""Input checks shared by every entry point: each error names the field and what is allowed."""
from __future__ import annotations

import math
from typing import Any

import numpy as np


def positive(value: Any, name: str) -> float:
    v = finite_scalar(value, name)
    if not v > 0:
        raise ValueError(f"{name} must be > 0, got {v!r}")
    return v


def positive_or_inf(value: Any, name: str) -> float:
    """A real number > 0, +inf allowed (NaN and -inf are not)."""
    if isinstance(value, (float, np.floating)) and not isinstance(value, bool) and float(value) == math.inf:
        return math.inf
    v = finite_scalar(value, name)
    if not v > 0:
        raise ValueError(f"{name} must be > 0 (or inf), got {v!r}")
    return v


def non_negative(value: Any, name: str) -> float:
    v = finite_scalar(value, name)
    if v < 0:
        raise ValueError(f"{name} must be >= 0, got {v!r}")
    return v


def finite_scalar(value: Any, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a real number, got {type(value).__name__} {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {v!r}")
    return v


def integer(value: Any, name: str, lo: int, hi: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name} must be an integer, got {type(value).__name__} {value!r}")
    v = int(value)
    if v < lo or (hi is not None and v > hi):
        allowed = f"[{lo}, {hi}]" if hi is not None else f">= {lo}"
        raise ValueError(f"{name} must be an integer in {allowed}, got {v}")
    return v


def array(value: Any, name: str, shape: tuple[int | None, ...]) -> np.ndarray:
    """A finite float64 C-contiguous array of the given shape (None: any length).

    Booleans, strings and complex numbers are rejected, not converted (True -> 1.0, "1" -> 1.0
    and 1+2j -> 1.0 would otherwise pass silently)."""
    if isinstance(value, (list, tuple)):
        found, bad = _first_non_real(value)
        if found:
            raise ValueError(f"{name} must hold real numbers, got {type(bad).__name__} {bad!r}")
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be an array of real numbers: {exc}") from None
    if raw.dtype.kind == "O":
        found, bad = _first_non_real(raw.ravel().tolist())
        if found:
            raise ValueError(f"{name} must hold real numbers, got {type(bad).__name__} {bad!r}")
    elif raw.dtype.kind not in "iuf":
        raise ValueError(f"{name} must hold real numbers, got an array of dtype {raw.dtype}")
    try:
        a = raw.astype(np.float64, copy=False)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be an array of real numbers: {exc}") from None
    if a.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, a.shape)):
        want = "(" + ", ".join("K" if s is None else str(s) for s in shape) + ("," if len(shape) == 1 else "") + ")"
        raise ValueError(f"{name} must have shape {want}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        bad = np.argwhere(~np.isfinite(a))[0]
        raise ValueError(f"{name} must be finite; entry {tuple(int(i) for i in bad)} is {a[tuple(bad)]!r}")
    return np.ascontiguousarray(a)


def _first_non_real(seq: Any) -> tuple[bool, Any]:
    """(True, the first element of a (nested) list/tuple that is not a real number -- bool
    counts as not real), or (False, None)."""
    stack = [seq]
    while stack:
        s = stack.pop()
        for v in s:
            if isinstance(v, (list, tuple)):
                stack.append(v)
            elif isinstance(v, np.ndarray):
                if v.dtype.kind not in "iuf":
                    if v.dtype.kind == "O":
                        stack.append(v.ravel().tolist())
                    else:
                        return True, v
            elif isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.integer, np.floating)):
                return True, v
    return False, None
