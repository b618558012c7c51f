"""Plain data for JSON: the conversion every saved file goes through (result.json,
simulation.json, a sweep's rows and definition), and atomic writes: a file is replaced whole
or not at all."""
from __future__ import annotations

import json
import math
import os
import uuid
from contextlib import contextmanager
from dataclasses import asdict, is_dataclass
from typing import Any, Iterator

import numpy as np

__all__ = ["plain_data", "atomic_file", "write_json_atomic"]


def plain_data(v: Any) -> Any:
    """JSON-safe plain data: numpy arrays -> lists, non-finite floats -> None (JSON has no
    NaN), dataclasses -> dicts, enums that are str -> their value."""
    if is_dataclass(v) and not isinstance(v, type):
        return plain_data(asdict(v))
    if isinstance(v, np.ndarray):
        return plain_data(v.tolist())
    if isinstance(v, (list, tuple)):
        return [plain_data(x) for x in v]
    if isinstance(v, dict):
        return {str(k): plain_data(x) for k, x in v.items()}
    if isinstance(v, (np.floating, float)):
        f = float(v)
        return f if math.isfinite(f) else None
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, np.bool_):
        return bool(v)
    return v


@contextmanager
def atomic_file(path: str) -> Iterator[str]:
    """A temporary path beside `path` to write the file into; renamed onto `path` when the
    block ends without an exception (then a reader finds the old file or the new one, never
    half of one)."""
    tmp = f"{path}.{uuid.uuid4().hex[:8]}.tmp"
    yield tmp
    os.replace(tmp, path)


def write_json_atomic(path: str, obj: Any) -> None:
    """Write `obj` (plain data) as JSON at `path` atomically (`atomic_file`), flushed to disk
    before the rename."""
    with atomic_file(path) as tmp, open(tmp, "w") as f:
        json.dump(obj, f, indent=2)
        f.flush()
        os.fsync(f.fileno())
