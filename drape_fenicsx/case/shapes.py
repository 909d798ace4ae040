"""Case-file tool shapes: ``shape = { type = ..., ... }`` tables, one spec per ``type``.

Primitives (``drape_fenicsx.tools``): ``plane``, ``sphere``, ``cylinder``, ``torus``, ``box``,
``plate_with_hole``; composites ``union`` / ``intersection`` (``children``) and ``difference``
(``base`` minus ``cut``); the tooling shapes (``drape_fenicsx.tooling``): ``double_dome``,
``dilated``, ``round_difference``, ``round_intersection`` and ``stl`` (a triangulated surface).
Every shape takes an ``offset_mm`` translation. Examples (TOML, inside a ``[[tools]]`` table)::

    shape = { type = "sphere", center_mm = [0, 0, 50.6], radius_mm = 50 }
    shape = { type = "double_dome", center_mm = [0, 0, 52], dome_radius_mm = 50,
              dome_spacing_mm = 150, saddle_radius_mm = 145, extrude = "up" }
    shape = { type = "stl", file = "tools/punch.stl", flip = false, scale_to_mm = 1.0 }  # relative to the case file

    [tools.shape]              # a die: block minus the dilated punch, rounded edge
    type = "round_difference"
    fillet_radius_mm = 10
    base = { type = "box", center_mm = [0, 0, -30], half_extents_mm = [235, 135, 30] }
    cut = { type = "dilated", distance_mm = 1.4, shape = { type = "double_dome", ... } }

Nested shapes are validated like any tool shape; an error names the nested key. STL paths are
relative to the working directory. ``spec.build()`` returns the ``Shape``; ``build_shape(table)``
validates and builds a plain table (``DoubleDomeGeometry.case_tables()`` writes such tables).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Literal

from pydantic import Field, ValidationInfo, field_validator, model_validator

from drape_fenicsx.case.base import Strict, Vec3, allowed, context_file, resolve_path, tagged


def _nonzero(v, name):
    if v is not None and math.hypot(*v) == 0:
        raise ValueError(f"{name} must be a non-zero vector")


class _Shape(Strict):
    """Base: every shape may be translated by ``offset_mm``."""

    offset_mm: Vec3 | None = None

    def build(self):
        from drape_fenicsx.tools import Translated

        shape = self._build()
        return shape if self.offset_mm is None else Translated(shape, tuple(self.offset_mm))


class PlaneSpec(_Shape):
    type: Literal["plane"]
    point_mm: Vec3
    normal: Vec3 = Field(**allowed("non-zero vector pointing out of the tool (towards the ply)"))

    @model_validator(mode="after")
    def _check(self):
        _nonzero(self.normal, "normal")
        return self

    def _build(self):
        from drape_fenicsx.tools import Plane

        return Plane(self.point_mm, self.normal)


class SphereSpec(_Shape):
    type: Literal["sphere"]
    center_mm: Vec3
    radius_mm: float = Field(gt=0, **allowed("> 0 mm"))

    def _build(self):
        from drape_fenicsx.tools import Sphere

        return Sphere(self.center_mm, self.radius_mm)


class CylinderSpec(_Shape):
    type: Literal["cylinder"]
    point_mm: Vec3
    axis: Vec3 = Field(**allowed("non-zero vector"))
    radius_mm: float = Field(gt=0, **allowed("> 0 mm"))
    half_length_mm: float | None = Field(None, gt=0, **allowed("> 0 mm, or absent for infinite"))

    @model_validator(mode="after")
    def _check(self):
        _nonzero(self.axis, "axis")
        return self

    def _build(self):
        from drape_fenicsx.tools import Cylinder

        return Cylinder(self.point_mm, self.axis, self.radius_mm, self.half_length_mm)


class TorusSpec(_Shape):
    type: Literal["torus"]
    center_mm: Vec3
    axis: Vec3 = Field(**allowed("non-zero vector"))
    major_radius_mm: float = Field(gt=0, **allowed("> 0 mm"))
    minor_radius_mm: float = Field(gt=0, **allowed("> 0 mm"))

    @model_validator(mode="after")
    def _check(self):
        _nonzero(self.axis, "axis")
        return self

    def _build(self):
        from drape_fenicsx.tools import Torus

        return Torus(self.center_mm, self.axis, self.major_radius_mm, self.minor_radius_mm)


class BoxSpec(_Shape):
    type: Literal["box"]
    center_mm: Vec3
    half_extents_mm: Vec3
    fillet_radius_mm: float = Field(0.0, ge=0, **allowed(">= 0 mm and < every half extent"))

    @model_validator(mode="after")
    def _check(self):
        if min(self.half_extents_mm) <= 0 or self.fillet_radius_mm >= min(self.half_extents_mm):
            raise ValueError("half extents must be > 0 and larger than the fillet radius")
        return self

    def _build(self):
        from drape_fenicsx.tools import RoundedBox

        return RoundedBox(self.center_mm, self.half_extents_mm, self.fillet_radius_mm)


class PlateWithHoleSpec(_Shape):
    type: Literal["plate_with_hole"]
    point_mm: Vec3
    normal: Vec3 = Field(**allowed("non-zero vector pointing out of the plate (towards the ply)"))
    hole_radius_mm: float = Field(gt=0, **allowed("> 0 mm"))
    fillet_radius_mm: float = Field(0.0, ge=0, **allowed(">= 0 mm"))

    @model_validator(mode="after")
    def _check(self):
        _nonzero(self.normal, "normal")
        return self

    def _build(self):
        from drape_fenicsx.tools import PlateWithHole

        return PlateWithHole(self.point_mm, self.normal, self.hole_radius_mm, self.fillet_radius_mm)


class UnionSpec(_Shape):
    type: Literal["union"]
    children: list["ShapeSpec"] = Field(min_length=2, **allowed("a list of at least 2 shapes"))

    def _build(self):
        from drape_fenicsx.tools import Union

        return Union([c.build() for c in self.children])


class IntersectionSpec(_Shape):
    type: Literal["intersection"]
    children: list["ShapeSpec"] = Field(min_length=2, **allowed("a list of at least 2 shapes"))

    def _build(self):
        from drape_fenicsx.tools import Intersection

        return Intersection([c.build() for c in self.children])


class DifferenceSpec(_Shape):
    type: Literal["difference"]
    base: "ShapeSpec"
    cut: "ShapeSpec"

    def _build(self):
        from drape_fenicsx.tools import Difference

        return Difference(self.base.build(), self.cut.build())


class DoubleDomeSpec(_Shape):
    type: Literal["double_dome"]
    center_mm: Vec3 = Field(**allowed("midpoint between the dome centres, on the axis (axis along x)"))
    dome_radius_mm: float = Field(gt=0, **allowed("> 0 mm"))
    dome_spacing_mm: float = Field(ge=0, **allowed(">= 0 mm (distance between the dome centres)"))
    saddle_radius_mm: float = Field(gt=0, **allowed("> 0 mm (concave radius of the saddle along the axis)"))
    extrude: Literal["up", "down", "none"] = Field("up", **allowed("up (punch), down, none (closed solid)"))

    @model_validator(mode="after")
    def _check(self):
        a, R, Rs = 0.5 * self.dome_spacing_mm, self.dome_radius_mm, self.saddle_radius_mm
        if a >= R + Rs or math.sqrt((R + Rs) ** 2 - a * a) - Rs <= 0:
            raise ValueError("the saddle closes: increase saddle_radius_mm or reduce dome_spacing_mm "
                             "(need sqrt((R + R_s)^2 - (spacing/2)^2) > R_s)")
        return self

    def _build(self):
        from drape_fenicsx.tooling.primitives import DoubleDome

        return DoubleDome(tuple(self.center_mm), 0.5 * float(self.dome_spacing_mm), float(self.dome_radius_mm),
                          float(self.saddle_radius_mm), self.extrude)


class DilatedSpec(_Shape):
    type: Literal["dilated"]
    distance_mm: float = Field(**allowed("growth of the solid, mm (exact offset for >= 0)"))
    shape: "ShapeSpec"

    def _build(self):
        from drape_fenicsx.tooling.primitives import Dilated

        return Dilated(self.shape.build(), float(self.distance_mm))


class RoundDifferenceSpec(_Shape):
    type: Literal["round_difference"]
    base: "ShapeSpec"
    cut: "ShapeSpec"
    fillet_radius_mm: float = Field(0.0, ge=0, **allowed(">= 0 mm (radius of the rounded edge)"))

    def _build(self):
        from drape_fenicsx.tooling.primitives import RoundDifference

        return RoundDifference(self.base.build(), self.cut.build(), float(self.fillet_radius_mm))


class RoundIntersectionSpec(_Shape):
    type: Literal["round_intersection"]
    children: list["ShapeSpec"] = Field(min_length=2, max_length=2, **allowed("exactly two shapes"))
    fillet_radius_mm: float = Field(0.0, ge=0, **allowed(">= 0 mm"))

    def _build(self):
        from drape_fenicsx.tooling.primitives import RoundIntersection

        return RoundIntersection([c.build() for c in self.children], float(self.fillet_radius_mm))


class StlSpec(_Shape):
    type: Literal["stl"]
    file: str = Field(min_length=1, **allowed("an existing STL (or other meshio surface) file"))
    flip: bool = Field(False, **allowed("reverse the normals (open surfaces: they must point to the ply)"))
    scale_to_mm: float = Field(1.0, gt=0, **allowed("> 0 (file units -> mm, e.g. 1000 for metres)"))
    exact_within_mm: float = Field(5.0, gt=0, **allowed("> 0 mm (exact closest-point search band)"))

    @field_validator("file")
    @classmethod
    def _relative_to_case(cls, v, info: ValidationInfo):
        return resolve_path(v, context_file(info))  # the one rule: relative to the case file

    @model_validator(mode="after")
    def _check(self):
        if not Path(self.file).is_file():
            raise ValueError(f"STL file {self.file!r} not found (a relative path is relative to the case file)")
        # read and check the surface now, identically on every rank (a clean error, not a failure
        # half-way through building the run)
        from drape_fenicsx.tooling.mesh_tool import TriangulatedShape

        try:
            TriangulatedShape.check_file(self.file, self.scale_to_mm)
        except (ValueError, OSError) as err:
            raise ValueError(f"STL file {self.file!r}: {err}") from None
        return self

    def _build(self):
        from drape_fenicsx.tooling.mesh_tool import TriangulatedShape

        return TriangulatedShape.from_file(self.file, flip=self.flip, scale=self.scale_to_mm,
                                           exact_within_mm=self.exact_within_mm)


ShapeSpec = tagged("shape type", (PlaneSpec, SphereSpec, CylinderSpec, TorusSpec, BoxSpec, PlateWithHoleSpec,
                                  UnionSpec, IntersectionSpec, DifferenceSpec, DoubleDomeSpec, DilatedSpec,
                                  RoundDifferenceSpec, RoundIntersectionSpec, StlSpec))
for _spec in (UnionSpec, IntersectionSpec, DifferenceSpec, DilatedSpec, RoundDifferenceSpec, RoundIntersectionSpec):
    _spec.model_rebuild()



class _ShapeTable(Strict):
    shape: ShapeSpec


def build_shape(table: dict, file=None):
    """Validate a shape table (as in a case file) and build the ``Shape``; ``CaseError`` if invalid."""
    from drape_fenicsx.case.base import validate

    return validate(_ShapeTable, {"shape": table}, file=file).shape.build()
