"""Rigid tools: signed-distance geometry in UFL plus a prescribed motion.

A tool is a solid region; its signed distance g(x) is positive outside, the outward
gradient n = dg/dx points from the tool towards the ply. Primitives compose by union
(min), intersection (max), difference and translation. All lengths in mm.

Tools are data: a case-file table, e.g. ``{type = "sphere", center_mm = [0, 0, 50.6],
radius_mm = 50}``, is validated and built by ``drape_fenicsx.case.shapes``.
Each tool moves along its unit ``direction``: position offset d(t) = s(t) * direction,
with the travel s(t) either prescribed (a time table) or, for force control (blank
holders), solved so that the tool's normal contact force equals the target.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import ufl

from drape_fenicsx.tables import Table1D

_EPS2 = 1e-20  # keeps sqrt differentiable at 0 (gap error 1e-10 mm)


def _vec(v):
    return ufl.as_vector([float(c) for c in v])


def _unit(v):
    v = np.asarray(v, dtype=float)
    n = np.linalg.norm(v)
    if n == 0:
        raise ValueError("direction vector must be non-zero")
    return v / n


def _norm(v):
    return ufl.sqrt(ufl.dot(v, v) + _EPS2)


class Shape:
    """Signed-distance geometry; subclasses implement ``sdf(x)`` for a UFL 3-vector x."""

    def sdf(self, x):  # pragma: no cover - interface
        raise NotImplementedError

    def sdf_numpy(self, x: np.ndarray) -> np.ndarray:
        """Signed distance at points (N, 3) with numpy (initial checks, tests)."""
        raise NotImplementedError


@dataclass
class Plane(Shape):
    point: tuple
    normal: tuple  # outward (towards the ply)

    def sdf(self, x):
        return ufl.dot(x - _vec(self.point), _vec(_unit(self.normal)))

    def sdf_numpy(self, x):
        return (x - np.asarray(self.point)) @ _unit(self.normal)


@dataclass
class Sphere(Shape):
    center: tuple
    radius: float

    def sdf(self, x):
        return _norm(x - _vec(self.center)) - self.radius

    def sdf_numpy(self, x):
        return np.linalg.norm(x - np.asarray(self.center), axis=1) - self.radius


def _axial(x, point, axis):
    a = _vec(_unit(axis))
    r = x - _vec(point)
    z = ufl.dot(r, a)
    rho = _norm(r - z * a)
    return rho, z


def _axial_np(x, point, axis):
    a = _unit(axis)
    r = x - np.asarray(point)
    z = r @ a
    rho = np.linalg.norm(r - z[:, None] * a, axis=1)
    return rho, z


def _length2(a, b):
    return ufl.sqrt(a * a + b * b + _EPS2)


@dataclass
class Cylinder(Shape):
    point: tuple
    axis: tuple
    radius: float
    half_length: float | None = None  # None: infinite

    def sdf(self, x):
        rho, z = _axial(x, self.point, self.axis)
        d1 = rho - self.radius
        if self.half_length is None:
            return d1
        d2 = abs(z) - self.half_length
        return ufl.min_value(ufl.max_value(d1, d2), 0.0) + _length2(ufl.max_value(d1, 0.0), ufl.max_value(d2, 0.0))

    def sdf_numpy(self, x):
        rho, z = _axial_np(x, self.point, self.axis)
        d1 = rho - self.radius
        if self.half_length is None:
            return d1
        d2 = np.abs(z) - self.half_length
        return np.minimum(np.maximum(d1, d2), 0) + np.hypot(np.maximum(d1, 0), np.maximum(d2, 0))


@dataclass
class Torus(Shape):
    center: tuple
    axis: tuple
    major_radius: float
    minor_radius: float

    def sdf(self, x):
        rho, z = _axial(x, self.center, self.axis)
        return _length2(rho - self.major_radius, z) - self.minor_radius

    def sdf_numpy(self, x):
        rho, z = _axial_np(x, self.center, self.axis)
        return np.hypot(rho - self.major_radius, z) - self.minor_radius


@dataclass
class RoundedBox(Shape):
    center: tuple
    half_extents: tuple
    fillet_radius: float = 0.0

    def sdf(self, x):
        r = self.fillet_radius
        q = [abs(x[i] - self.center[i]) - (self.half_extents[i] - r) for i in range(3)]
        outside = ufl.sqrt(sum(ufl.max_value(qi, 0.0) ** 2 for qi in q) + _EPS2)
        inside = ufl.min_value(ufl.max_value(q[0], ufl.max_value(q[1], q[2])), 0.0)
        return outside + inside - r

    def sdf_numpy(self, x):
        r = self.fillet_radius
        q = np.abs(x - np.asarray(self.center)) - (np.asarray(self.half_extents) - r)
        outside = np.linalg.norm(np.maximum(q, 0), axis=1)
        inside = np.minimum(q.max(axis=1), 0)
        return outside + inside - r


@dataclass
class PlateWithHole(Shape):
    """Half-space solid with a circular opening whose edge is filleted (a die or holder).

    point: centre of the opening on the face; normal: face normal pointing out of the
    solid (towards the ply); the solid is the side opposite to ``normal``.
    """

    point: tuple
    normal: tuple
    hole_radius: float
    fillet_radius: float = 0.0

    def _q(self, rho, z):
        r = self.fillet_radius
        return self.hole_radius - rho + r, z + r

    def sdf(self, x):
        rho, z = _axial(x, self.point, self.normal)
        q1, q2 = self._q(rho, z)
        r = self.fillet_radius
        return _length2(ufl.max_value(q1, 0.0), ufl.max_value(q2, 0.0)) + ufl.min_value(ufl.max_value(q1, q2), 0.0) - r

    def sdf_numpy(self, x):
        rho, z = _axial_np(x, self.point, self.normal)
        q1, q2 = self._q(rho, z)
        r = self.fillet_radius
        return np.hypot(np.maximum(q1, 0), np.maximum(q2, 0)) + np.minimum(np.maximum(q1, q2), 0) - r


@dataclass
class Union(Shape):
    children: list

    def sdf(self, x):
        d = self.children[0].sdf(x)
        for c in self.children[1:]:
            d = ufl.min_value(d, c.sdf(x))
        return d

    def sdf_numpy(self, x):
        return np.min([c.sdf_numpy(x) for c in self.children], axis=0)


@dataclass
class Intersection(Shape):
    children: list

    def sdf(self, x):
        d = self.children[0].sdf(x)
        for c in self.children[1:]:
            d = ufl.max_value(d, c.sdf(x))
        return d

    def sdf_numpy(self, x):
        return np.max([c.sdf_numpy(x) for c in self.children], axis=0)


@dataclass
class Difference(Shape):
    base: Shape
    cut: Shape

    def sdf(self, x):
        return ufl.max_value(self.base.sdf(x), -self.cut.sdf(x))

    def sdf_numpy(self, x):
        return np.maximum(self.base.sdf_numpy(x), -self.cut.sdf_numpy(x))


@dataclass
class Translated(Shape):
    child: Shape
    offset: tuple

    def sdf(self, x):
        return self.child.sdf(x - _vec(self.offset))

    def sdf_numpy(self, x):
        return self.child.sdf_numpy(x - np.asarray(self.offset))


@dataclass
class Tool:
    """A rigid tool: geometry, motion along ``direction`` and interface properties.

    control: "fixed", "displacement" (travel table s(t) in mm) or "force" (target normal
    force table F(t) in N along ``direction``; the travel is solved for).
    """

    name: str
    shape: Shape
    direction: tuple = (0.0, 0.0, -1.0)
    control: str = "fixed"
    travel: Table1D | None = None  # time [s] -> travel [mm]
    force: Table1D | None = None  # time [s] -> force [N]
    friction: float = 0.0
    penalty: float | None = None  # N/mm^3; None: automatic (see FormingModel)
    max_travel: float = math.inf  # force control: stop with an error beyond this travel
    interface: object = None  # friction law with critical_stress(p, slip_rate, temperature, ...); None: Coulomb
    meta: dict = field(default_factory=dict)
    layers: tuple | None = None  # layer indices of a stack the tool acts on (None: all), e.g. foam on a diaphragm

    def __post_init__(self):
        self.direction = tuple(_unit(self.direction))
        if self.control not in ("fixed", "displacement", "force"):
            raise ValueError(f"tool {self.name}: unknown control {self.control!r}")

    def travel_at(self, t: float) -> float:
        if self.control == "displacement" and self.travel is not None:
            return float(self.travel(t))
        return 0.0

    def force_at(self, t: float) -> float:
        return float(self.force(t)) if self.force is not None else 0.0


def constant_speed_travel(speed_mm_s: float, start_s: float, stroke_mm: float) -> Table1D:
    """Travel table for a tool moving at constant speed from start_s until stroke_mm."""
    if speed_mm_s <= 0:
        raise ValueError("speed must be positive")
    t_end = start_s + stroke_mm / speed_mm_s
    times = (0.0, start_s, t_end, t_end + 1e9) if start_s > 0 else (0.0, t_end, t_end + 1e9)
    travel = (0.0, 0.0, stroke_mm, stroke_mm) if start_s > 0 else (0.0, stroke_mm, stroke_mm)
    return Table1D(times, travel)
