"""Strict JSON for every results file the package writes (summary.json, verdict.json, reports).

NaN and Infinity are not JSON: jq, JavaScript and other strict readers refuse a file that holds
them. A value that does not exist, such as a non-finite one, is written as null; numpy scalars
and arrays become plain numbers and lists, keys become strings, anything else its ``str``.
"""

from __future__ import annotations

import json
import math

import numpy as np


def strict_json(o):
    """``o`` with every NaN or infinity replaced by None and numpy values by Python ones."""
    if isinstance(o, dict):
        return {str(k): strict_json(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [strict_json(v) for v in o]
    if isinstance(o, np.ndarray):
        return strict_json(o.tolist())
    if isinstance(o, np.generic):
        o = o.item()
    if isinstance(o, float) and not math.isfinite(o):
        return None
    return o


def dumps(o, **kwargs) -> str:
    """``json.dumps`` of ``strict_json(o)``; refuses NaN rather than writing it."""
    return json.dumps(strict_json(o), allow_nan=False, default=str, **kwargs)


def numpy_default(o):
    """``default`` for files only this package reads back (checkpoint manifests), where a NaN
    must come back as NaN: numpy scalars and arrays as Python values, anything else its str."""
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)
