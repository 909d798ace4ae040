"""Segmented stamps (the NCF paper): rigid stamps, each with its own displacement profile along
its own (possibly slanted) direction, starting at its own time.

A stamp is an ordinary displacement-controlled ``Tool``: its offset is d(t) = s(t) m, with
m the unit direction and s(t) the travel table. ``stamp_travel_table`` turns a profile
given in the stamp's own clock (time since its start, travel) into the global table:
shifted by the start time, zero before it and held at the last travel after it (a plain
``Table1D`` would extrapolate the last segment). In a case file this is

    [[tools]]
    name = "S5"
    shape = { type = "box", ... }
    motion = { control = "displacement", direction = [0.5, 0.0, -1.0], start_s = 0.4,
               travel_table = { x = [0.0, 0.3, 0.6], y = [0.0, 4.0, 12.0] } }

(``start_s`` delays the table, the direction is normalised). The NCF paper sequence: blank-
holder stamps first, then several stamps together with different profiles (a wedge among
them), then slanted ones, giving a continuous forming slope that drives the stack outwards.
"""

from __future__ import annotations

import numpy as np

from drape_fenicsx.tables import Table1D
from drape_fenicsx.tools import Tool

_HOLD = 1e9  # s, "for ever" after the last profile point


def stamp_travel_table(times, travels, start_s: float = 0.0) -> Table1D:
    """Global travel table (time s -> travel mm) of a profile in the stamp's own clock
    (times from the stamp's start, travel 0 at the first point): shifted by ``start_s``,
    0 before, held after the last point."""
    t = np.asarray(times, dtype=float)
    s = np.asarray(travels, dtype=float)
    if t.ndim != 1 or t.size < 2 or t.size != s.size:
        raise ValueError("a stamp profile needs at least two (time, travel) points")
    if np.any(np.diff(t) <= 0):
        raise ValueError("stamp profile times must be strictly increasing")
    if start_s < 0:
        raise ValueError("start_s must be >= 0")
    t = t + float(start_s)
    if s[0] != 0.0:
        raise ValueError("a stamp profile starts at travel 0 mm")
    xs, ys = list(t), list(s)
    if xs[0] > 0.0:
        xs, ys = [0.0] + xs, [0.0] + ys
    xs.append(xs[-1] + _HOLD)
    ys.append(ys[-1])
    return Table1D(tuple(xs), tuple(ys))


def stamp(name: str, shape, direction, times, travels, start_s: float = 0.0, friction: float = 0.2,
          **tool_options) -> Tool:
    """A displacement-controlled stamp: ``times``/``travels`` in its own clock, from ``start_s``."""
    return Tool(name, shape, tuple(direction), "displacement", stamp_travel_table(times, travels, start_s),
                friction=friction, **tool_options)


def start_time(tool: Tool, tol: float = 1e-12) -> float:
    """First time at which the stamp's travel leaves zero."""
    tab = tool.travel
    if tab is None:
        return float("inf")
    x, y = np.asarray(tab.x), np.asarray(tab.y)
    moving = np.flatnonzero(np.abs(y[1:]) > tol)
    return float(x[moving[0]]) if moving.size else float("inf")


def start_order(tools) -> list[str]:
    """Names of the displacement-controlled tools in the order they start moving."""
    moving = [t for t in tools if t.control == "displacement"]
    return [t.name for t in sorted(moving, key=start_time)]


def stamp_positions(tools, times) -> dict:
    """Offset vectors d(t) = s(t) m (mm), shape (len(times), 3), per tool name."""
    times = np.atleast_1d(np.asarray(times, dtype=float))
    return {t.name: np.array([t.travel_at(x) * np.asarray(t.direction) for x in times]) for t in tools}
