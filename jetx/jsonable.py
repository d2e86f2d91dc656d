"""numpy values as plain JSON: one conversion for every JSON column and file jetx writes."""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def to_jsonable(obj: Any) -> Any:
    """`obj` with numpy scalars and arrays inside dicts, lists and tuples turned into plain Python.

    Non-finite floats become None: `json.dumps` would write them as NaN / Infinity, which is not JSON
    (browsers' and most other readers' parsers refuse it). Dict keys become strings.
    """
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        f = float(obj)
        return f if math.isfinite(f) else None
    if isinstance(obj, np.generic):
        return obj.item()
    return obj
