"""Case files (TOML): schema, validation with clear errors, and construction of a run.

Units: mm, N, s, MPa, degrees Celsius; every key carries its unit in its name
(``thickness_mm``, ``speed_mm_s``, ``force_N`` ...). Angles are in degrees. The one
textile exception is ``areal_weight_g_m2`` (g/m^2).

Every bad value raises one ``CaseError`` naming the file, the key and the allowed range,
identically on every MPI rank (each rank validates the same file), so a bad case never
hangs a parallel run. Material and shape types are registries: a module adds a type by
registering a pydantic model with a ``build()`` method (see ``register_material``).

See ``demos/hemisphere.toml`` for a complete, commented example.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from drape_fenicsx.errors import CaseError

UNITS = "mm-N-s-MPa-degC"


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)  # TOML has nan and inf


def _range(description: str):
    return {"description": description}


# ----------------------------------------------------------------------------- materials
class TableSpec(Strict):
    x: list[float] = Field(min_length=2, **_range("at least 2 strictly increasing values"))
    y: list[float] = Field(min_length=2, **_range("as many values as x"))

    @model_validator(mode="after")
    def _check(self):
        if len(self.x) != len(self.y):
            raise ValueError("x and y must have the same length")
        if any(b <= a for a, b in zip(self.x, self.x[1:])):
            raise ValueError("x must be strictly increasing")
        return self

    def build(self):
        from drape_fenicsx.tables import Table1D

        return Table1D(tuple(self.x), tuple(self.y))


class TensionSpec(Strict):
    stiffness_N_per_mm: float = Field(gt=0, **_range("> 0 N/mm (tension per unit width per unit strain)"))
    compression_factor: float = Field(0.01, ge=0, le=1, **_range("0 <= factor <= 1"))
    table: TableSpec | None = Field(None, **_range("x: engineering strain, y: tension N/mm"))


class ShearSpec(Strict):
    polynomial_N_per_mm: list[float] | None = Field(
        None, **_range("coefficients c1..cn of tau = sum c_k |gamma|^k, gamma in rad, tau in N/mm"))
    table_deg: TableSpec | None = Field(None, **_range("x: shear angle deg (>= 0), y: tau N/mm"))
    locking_angle_deg: float | None = Field(None, gt=0, lt=90, **_range("0 < angle < 90 deg"))
    locking_stiffness_N_per_mm: float = Field(0.0, ge=0, **_range(">= 0 N/mm per rad^2"))

    @model_validator(mode="after")
    def _one(self):
        if (self.polynomial_N_per_mm is None) == (self.table_deg is None):
            raise ValueError("give exactly one of polynomial_N_per_mm or table_deg")
        if self.polynomial_N_per_mm is not None and all(c == 0 for c in self.polynomial_N_per_mm):
            raise ValueError("the shear law must not be identically zero")
        return self

    def build(self):
        from drape_fenicsx.materials import ShearLaw

        return ShearLaw(polynomial=tuple(self.polynomial_N_per_mm or (0.0,)),
                        table_deg=self.table_deg.build() if self.table_deg else None,
                        locking_angle_deg=self.locking_angle_deg,
                        locking_stiffness=self.locking_stiffness_N_per_mm)


class BendingSpec(Strict):
    D1_Nmm: float = Field(gt=0, **_range("> 0 N mm (bending stiffness per width, fibre 1)"))
    D2_Nmm: float = Field(gt=0, **_range("> 0 N mm (fibre 2)"))
    D12_Nmm: float = Field(0.0, ge=0, **_range(">= 0 N mm"))
    D66_Nmm: float | None = Field(None, gt=0, **_range("> 0 N mm (twist)"))

    def build(self):
        from drape_fenicsx.materials import OrthotropicBending

        return OrthotropicBending(self.D1_Nmm, self.D2_Nmm, self.D12_Nmm, self.D66_Nmm)


class WovenSpec(Strict):
    type: Literal["woven"]
    tension_warp: TensionSpec
    tension_weft: TensionSpec
    shear: ShearSpec
    viscosity_Ns_per_mm: float = Field(0.0, ge=0, **_range(">= 0 N s/mm"))
    bending: BendingSpec | None = None

    def build(self, name: str):
        from drape_fenicsx.materials import FibreTension, WovenFabric

        def tension(t: TensionSpec):
            return FibreTension(t.stiffness_N_per_mm, t.compression_factor, t.table.build() if t.table else None)

        return WovenFabric((tension(self.tension_warp), tension(self.tension_weft)), self.shear.build(),
                           viscosity=self.viscosity_Ns_per_mm,
                           bending=self.bending.build() if self.bending else None, name=name)


MATERIAL_SPECS: dict[str, type[BaseModel]] = {"woven": WovenSpec}


def register_material(type_name: str, spec: type[BaseModel]):
    """Add a material type to case files (spec must define ``build(name)``)."""
    MATERIAL_SPECS[type_name] = spec


# ----------------------------------------------------------------------------- geometry
Vec3 = tuple[float, float, float]


class PlaneSpec(Strict):
    type: Literal["plane"]
    point_mm: Vec3
    normal: Vec3
    offset_mm: Vec3 | None = None


class SphereSpec(Strict):
    type: Literal["sphere"]
    center_mm: Vec3
    radius_mm: float = Field(gt=0, **_range("> 0 mm"))
    offset_mm: Vec3 | None = None


class CylinderSpec(Strict):
    type: Literal["cylinder"]
    point_mm: Vec3
    axis: Vec3
    radius_mm: float = Field(gt=0, **_range("> 0 mm"))
    half_length_mm: float | None = Field(None, gt=0, **_range("> 0 mm, or absent for infinite"))
    offset_mm: Vec3 | None = None


class TorusSpec(Strict):
    type: Literal["torus"]
    center_mm: Vec3
    axis: Vec3
    major_radius_mm: float = Field(gt=0, **_range("> 0 mm"))
    minor_radius_mm: float = Field(gt=0, **_range("> 0 mm"))
    offset_mm: Vec3 | None = None


class BoxSpec(Strict):
    type: Literal["box"]
    center_mm: Vec3
    half_extents_mm: Vec3
    fillet_radius_mm: float = Field(0.0, ge=0, **_range(">= 0 mm and < every half extent"))
    offset_mm: Vec3 | None = None

    @model_validator(mode="after")
    def _check(self):
        if min(self.half_extents_mm) <= 0 or self.fillet_radius_mm >= min(self.half_extents_mm):
            raise ValueError("half extents must be > 0 and larger than the fillet radius")
        return self


class PlateWithHoleSpec(Strict):
    type: Literal["plate_with_hole"]
    point_mm: Vec3
    normal: Vec3
    hole_radius_mm: float = Field(gt=0, **_range("> 0 mm"))
    fillet_radius_mm: float = Field(0.0, ge=0, **_range(">= 0 mm"))
    offset_mm: Vec3 | None = None


SHAPE_SPECS: dict[str, type[BaseModel]] = {
    "plane": PlaneSpec, "sphere": SphereSpec, "cylinder": CylinderSpec, "torus": TorusSpec,
    "box": BoxSpec, "plate_with_hole": PlateWithHoleSpec,
}
COMPOSITES = ("union", "intersection", "difference")


def validate_shape(d, loc: str, file) -> dict:
    """Validate a (possibly composite) shape table; returns it as a plain dict."""
    if not isinstance(d, dict) or "type" not in d:
        raise CaseError(file, loc, "a shape needs a 'type'", ", ".join(list(SHAPE_SPECS) + list(COMPOSITES)))
    kind = d["type"]
    if not isinstance(kind, str):
        raise CaseError(file, f"{loc}.type", f"must be a string (got {kind!r})",
                        ", ".join(list(SHAPE_SPECS) + list(COMPOSITES)))
    if kind in ("union", "intersection"):
        children = d.get("children")
        if not isinstance(children, list) or len(children) < 2:
            raise CaseError(file, f"{loc}.children", "needs a list of at least 2 shapes")
        extra = set(d) - {"type", "children", "offset_mm"}
        if extra:
            raise CaseError(file, f"{loc}.{sorted(extra)[0]}", "unknown key", "type, children, offset_mm")
        return {"type": kind, "children": [validate_shape(c, f"{loc}.children[{i}]", file) for i, c in
                                           enumerate(children)], "offset_mm": d.get("offset_mm")}
    if kind == "difference":
        extra = set(d) - {"type", "base", "cut", "offset_mm"}
        if extra:
            raise CaseError(file, f"{loc}.{sorted(extra)[0]}", "unknown key", "type, base, cut, offset_mm")
        return {"type": kind, "base": validate_shape(d.get("base"), f"{loc}.base", file),
                "cut": validate_shape(d.get("cut"), f"{loc}.cut", file), "offset_mm": d.get("offset_mm")}
    spec = SHAPE_SPECS.get(kind)
    if spec is None:
        raise CaseError(file, f"{loc}.type", f"unknown shape type {kind!r}",
                        ", ".join(list(SHAPE_SPECS) + list(COMPOSITES)))
    obj = _validate(spec, d, loc, file)
    for key in ("normal", "axis"):
        v = getattr(obj, key, None)
        if v is not None and math.hypot(*v) == 0:
            raise CaseError(file, f"{loc}.{key}", "must be a non-zero vector")
    return obj.model_dump()


# ----------------------------------------------------------------------------- the case
Point2 = tuple[float, float]


MAX_CELLS = 4e6  # elements of one blank mesh (a guard against unit typos)


class MeshSpec(Strict):
    kind: Literal["rectangle", "polygon"] = "rectangle"
    size_x_mm: float | None = Field(None, gt=0, **_range("> 0 mm (rectangle)"))
    size_y_mm: float | None = Field(None, gt=0, **_range("> 0 mm (rectangle)"))
    outline_mm: list[Point2] | None = Field(None, min_length=3, **_range("closed polygon, >= 3 (x, y) vertices"))
    element_size_mm: float = Field(5.0, gt=0, **_range("> 0 mm and <= the blank size"))
    center_mm: tuple[float, float] = (0.0, 0.0)
    stack_bottom_z_mm: float | None = Field(None, **_range("z of the underside of the stack; default -t_total/2"))

    @model_validator(mode="after")
    def _check(self):
        if self.kind == "rectangle":
            if self.size_x_mm is None or self.size_y_mm is None:
                raise ValueError("a rectangle blank needs size_x_mm and size_y_mm")
            if self.element_size_mm > min(self.size_x_mm, self.size_y_mm):
                raise ValueError("element_size_mm is larger than the blank")
            area = self.size_x_mm * self.size_y_mm
        elif self.outline_mm is None:
            raise ValueError("a polygon blank needs outline_mm")
        else:
            xs, ys = [p[0] for p in self.outline_mm], [p[1] for p in self.outline_mm]
            area = (max(xs) - min(xs)) * (max(ys) - min(ys))
        n_cells = 2.0 * (area / self.element_size_mm) / self.element_size_mm  # (no overflow to 1/0)
        if n_cells > MAX_CELLS:  # a typo (0.05 for 5 mm) would otherwise exhaust the memory
            raise ValueError(f"element_size_mm = {self.element_size_mm:g} mm gives about {n_cells:.3g} elements "
                             f"(more than {MAX_CELLS:.0e}); use a larger element size")
        return self

    def outline(self):
        import numpy as np

        if self.kind == "polygon":
            return np.asarray(self.outline_mm, dtype=float)
        from drape_fenicsx.meshes.fibre_aligned import rectangle_outline

        return rectangle_outline(self.size_x_mm, self.size_y_mm, self.center_mm)


class PlySpec(Strict):
    name: str = "ply"
    material: str
    thickness_mm: float = Field(gt=0, le=50, **_range("0 < thickness <= 50 mm"))
    fibre_angles_deg: list[float] = Field(default=[0.0, 90.0], min_length=1, max_length=2,
                                          **_range("one (UD) or two angles in degrees"))
    areal_weight_g_m2: float = Field(0.0, ge=0, **_range(">= 0 g/m^2"))
    z_mm: float = 0.0
    outline_mm: list[Point2] | None = Field(None, min_length=3,
                                            **_range("patch outline (polygon, >= 3 vertices); default the blank"))
    stage: int = Field(1, ge=1, **_range("integer >= 1: sequential forming sub-stack"))

    @model_validator(mode="after")
    def _check(self):
        a = self.fibre_angles_deg
        if len(a) == 2 and abs(math.sin(math.radians(a[1] - a[0]))) < 1e-3:
            raise ValueError("the two fibre directions must not be parallel")
        return self


class MotionSpec(Strict):
    control: Literal["fixed", "displacement", "force"] = "fixed"
    direction: Vec3 = (0.0, 0.0, -1.0)
    speed_mm_s: float | None = Field(None, gt=0, **_range("> 0 mm/s"))
    start_s: float = Field(0.0, ge=0, **_range(">= 0 s (also delays a travel_table: a stamp's start)"))
    travel_mm: float | None = Field(None, gt=0, **_range("> 0 mm (default: the process stroke)"))
    travel_table: TableSpec | None = Field(None, **_range("x: time s, y: travel mm"))
    force_N: float | None = Field(None, gt=0, **_range("> 0 N"))
    force_table: TableSpec | None = Field(None, **_range("x: time s, y: force N (> 0)"))
    max_travel_mm: float = Field(50.0, gt=0, **_range("> 0 mm"))

    @model_validator(mode="after")
    def _check(self):
        if math.hypot(*self.direction) == 0:
            raise ValueError("direction must be a non-zero vector")
        if self.control == "displacement" and self.speed_mm_s is None and self.travel_table is None:
            raise ValueError("a displacement-controlled tool needs speed_mm_s or travel_table")
        if self.control == "force" and self.force_N is None and self.force_table is None:
            raise ValueError("a force-controlled tool needs force_N or force_table")
        if self.force_table is not None and min(self.force_table.y) <= 0:
            raise ValueError("force_table forces must be > 0 N")
        return self


class ToolSpec(Strict):
    name: str = Field(min_length=1)
    shape: dict
    motion: MotionSpec = MotionSpec()
    friction: float = Field(0.0, ge=0, le=2, **_range("0 <= Coulomb coefficient <= 2"))
    penalty_N_mm3: float | None = Field(None, gt=0, **_range("> 0 N/mm^3 (default: automatic)"))
    # interface law of this tool (issue 4), validated by drape_fenicsx.case_interfaces
    interface: dict | None = Field(None, **_range("{ law = ..., preset = ... }, see drape_fenicsx.case_interfaces"))
    # layers of the stack the tool acts on (issue 5: foam guiding a diaphragm); default all
    layers: list[int] | None = Field(None, min_length=1, **_range("ply indices 0..n_plies-1 (bottom = 0)"))


class StageSpec(Strict):
    start_s: float = Field(ge=0, **_range(">= 0 s: time at which the plies of this stage join the run"))


class InterfacesSpec(Strict):
    """Ply-ply interfaces of a stack: Coulomb friction or an interface law (case_interfaces)."""

    ply_ply_friction: float = Field(0.2, ge=0, le=2, **_range("0 <= Coulomb coefficient <= 2"))
    ply_ply: dict | None = Field(None, **_range("{ law = ..., preset = ... }, see drape_fenicsx.case_interfaces"))


class ProcessSpec(Strict):
    stroke_mm: float = Field(gt=0, le=1000, **_range("0 < stroke <= 1000 mm"))
    stroke_tool: str
    gravity: bool = True
    gravity_mm_s2: Vec3 = (0.0, 0.0, -9810.0)
    end_time_s: float | None = Field(None, gt=0, **_range("> 0 s (default: when the stroke tool reaches the stroke)"))
    stages: list[StageSpec] = Field(default=[], **_range("one entry per sequential forming stage (stage 1 first)"))


class ExplicitSpec(Strict):
    """Settings of the explicit dynamic driver (``[solver] scheme = "explicit"``)."""

    mass_scaling: float | None = Field(None, ge=1, le=1e8, **_range(
        "1 <= factor <= 1e8 (areal mass x factor; default: [solver] mass_scaling, else 1000)"))
    time_step_safety: float = Field(0.9, gt=0, le=1, **_range("0 < factor <= 1 (of the stable step bound)"))
    contact_damping_ratio: float = Field(0.2, ge=0, le=1, **_range("0 <= fraction of critical damping <= 1"))
    output_rows: int = Field(100, ge=2, le=100000, **_range("2 to 100000 history rows over the run"))
    stable_step_every: int = Field(200, ge=1, le=100000, **_range("1 to 100000 steps between stable-step updates"))
    screening_margin_mm: float = Field(0.25, gt=0, le=50, **_range("0 < margin <= 50 mm"))
    # Newton (the implicit solver) for one increment at rest: at the start (settle under gravity and
    # the holders), and at the end (the trust check; its state becomes the result)
    initial_equilibrium: bool = True
    equilibrium_check: bool = True
    equilibrium_increment_s: float = Field(0.01, gt=0, le=10, **_range("0 < dt <= 10 s"))


class SolverSpec(Strict):
    # implicit: Newton (SNES) in adaptive increments, the reference; explicit: central differences
    scheme: Literal["implicit", "explicit"] = "implicit"
    explicit: ExplicitSpec = ExplicitSpec()
    initial_increment_s: float = Field(0.1, gt=0, **_range("> 0 s"))
    min_increment_s: float = Field(1e-4, gt=0, **_range("> 0 s and <= initial_increment_s"))
    max_increment_s: float = Field(0.25, gt=0, **_range(">= initial_increment_s"))
    damping_Ns_per_mm3: float = Field(1e-6, ge=0, **_range(">= 0 N s/mm^3"))
    # inertia of the areal mass times this factor (0 = quasi-static, no inertia term)
    mass_scaling: float = Field(0.0, ge=0, le=1e6, **_range("0 <= factor <= 1e6"))
    friction_regularisation_mm: float = Field(0.01, gt=0, le=1, **_range("0 < eps <= 1 mm"))
    # slip-rate form (mm/s): eps = v_eps * dt, friction independent of the step size; when
    # given it replaces friction_regularisation_mm (see drape_fenicsx.model.FormingModel)
    friction_regularisation_mm_s: float | None = Field(None, gt=0, le=1000, **_range("0 < v_eps <= 1000 mm/s"))
    penalty_factor: float = Field(0.1, gt=0, le=100, **_range("0 < alpha <= 100"))
    friction_model: Literal["regularised", "return_mapping"] = "regularised"
    # relaxed convergence after stagnation (drape_fenicsx.solver.FormingSolver._convergence_test)
    relaxed_residual_N: float = Field(1e-3, ge=0, le=1, **_range("0 <= residual 2-norm <= 1 N (0 disables)"))
    relaxed_after_iterations: int = Field(8, ge=1, le=100, **_range("1 to 100 Newton iterations"))
    petsc_options: dict[str, str | int | float | bool | None] = {}

    @model_validator(mode="after")
    def _check(self):
        if self.min_increment_s > self.initial_increment_s:
            raise ValueError("min_increment_s must be <= initial_increment_s")
        if self.max_increment_s < self.initial_increment_s:
            raise ValueError("max_increment_s must be >= initial_increment_s")
        return self


class OutputSpec(Strict):
    directory: str | None = Field(None, **_range("path; default results/<name>"))
    every: int = Field(1, ge=1, **_range("integer >= 1 (increments between field outputs)"))
    checkpoint_every: int = Field(0, ge=0, le=1_000_000,
                                  **_range("integer >= 0 (increments between restart checkpoints; 0 = none)"))
    png: bool = True
    vtx: bool = True


class Case(Strict):
    name: str = Field("case", min_length=1)
    units: Literal["mm-N-s-MPa-degC"] = UNITS
    mesh: MeshSpec
    materials: dict[str, dict]
    plies: list[PlySpec] = Field(min_length=1, max_length=64, **_range("1 to 64 plies, listed bottom to top"))
    interfaces: InterfacesSpec = InterfacesSpec()
    tools: list[ToolSpec] = Field(min_length=1)
    process: ProcessSpec
    solver: SolverSpec = SolverSpec()
    output: OutputSpec = OutputSpec()
    # ply temperature field (issue 4), validated by drape_fenicsx.case_interfaces
    temperature: dict | None = Field(None, **_range("kind = uniform | centre_to_edge | csv | preheat"))


# ----------------------------------------------------------------------------- loading
def _field_description(model: type[BaseModel], loc: tuple) -> str | None:
    cls = model
    desc = None
    for part in loc:
        if isinstance(part, int) or cls is None:
            continue
        fields = getattr(cls, "model_fields", None)
        if not fields or part not in fields:
            return None
        info = fields[part]
        desc = info.description
        ann = info.annotation
        cls = _model_in(ann)
    return desc


def _model_in(ann):
    import typing

    if isinstance(ann, type) and issubclass(ann, BaseModel):
        return ann
    for a in typing.get_args(ann):
        m = _model_in(a)
        if m is not None:
            return m
    return None


def _loc(parts) -> str:
    out = ""
    for p in parts:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out


def _validate(model: type[BaseModel], data, prefix: str, file):
    try:
        return model.model_validate(data)
    except ValidationError as err:
        lines = []
        first_key = None
        for e in err.errors():
            key = ".".join(x for x in [prefix, _loc(e["loc"])] if x)
            first_key = first_key or key
            allowed = _field_description(model, e["loc"])
            if e["type"] == "extra_forbidden":
                allowed = "keys of this table: " + ", ".join(_fields_at(model, e["loc"][:-1]))
                msg = "unknown key"
            else:
                msg = e["msg"].replace("Value error, ", "")
            got = e.get("input")
            got_s = "" if isinstance(got, dict) or e["type"] == "missing" else f" (got {got!r})"
            lines.append(f"[{key}] {msg}{got_s}" + (f" (allowed: {allowed})" if allowed else ""))
        if len(lines) == 1:
            raise CaseError(file, first_key, lines[0].split("] ", 1)[1]) from None
        raise CaseError(file, first_key, "several invalid values:\n  " + "\n  ".join(lines)) from None


def _fields_at(model, loc) -> list[str]:
    cls = model
    for part in loc:
        if isinstance(part, int):
            continue
        info = cls.model_fields.get(part)
        cls = _model_in(info.annotation) if info else None
        if cls is None:
            return []
    return list(cls.model_fields)


def read_toml(path) -> tuple[str, dict]:
    """(file name, parsed table) of a TOML input file; CaseError if missing or malformed."""
    path = Path(path)
    file = str(path)
    if not path.is_file():
        raise CaseError(file, "file", "case file not found", "an existing TOML file")
    try:
        return file, tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as err:
        raise CaseError(file, "toml", f"not valid TOML: {err}") from None


def load_case(path) -> tuple[Case, dict]:
    """Read and validate a case file. Returns (case, validated materials by name)."""
    file, data = read_toml(path)
    return parse_case(data, file)


def _check_outlines(case: Case, file):
    """Blank and patch polygons: simple, finite, non-degenerate, larger than one element (on every
    rank, before any mesh is built: the mesher runs on rank 0 only)."""
    from drape_fenicsx.meshes.quality import validate_element_size, validate_outline

    try:
        if case.mesh.kind == "polygon":
            xy = validate_outline(case.mesh.outline_mm, "mesh.outline_mm")
            validate_element_size(case.mesh.element_size_mm, xy, "mesh.element_size_mm")
        for i, p in enumerate(case.plies):
            if p.outline_mm is not None:
                xy = validate_outline(p.outline_mm, f"plies[{i}].outline_mm")
                validate_element_size(case.mesh.element_size_mm, xy, "mesh.element_size_mm")
    except CaseError as err:
        raise err.in_file(file) from None


def parse_case(data: dict, file: str | None = None) -> tuple[Case, dict]:
    case = _validate(Case, data, "", file)
    materials = {}
    for name, m in case.materials.items():
        kind = m.get("type") if isinstance(m, dict) else None
        spec = MATERIAL_SPECS.get(kind) if isinstance(kind, str) else None
        if spec is None:
            raise CaseError(file, f"materials.{name}.type", f"unknown material type {kind!r}",
                            ", ".join(MATERIAL_SPECS))
        materials[name] = _validate(spec, m, f"materials.{name}", file)
    shapes = [validate_shape(t.shape, f"tools[{i}].shape", file) for i, t in enumerate(case.tools)]
    names = [t.name for t in case.tools]
    for i, n in enumerate(names):
        if names.index(n) != i:
            raise CaseError(file, f"tools[{i}].name", f"duplicate tool name {n!r}", "unique names")
    _check_outlines(case, file)
    n_stages = max(1, len(case.process.stages))
    for i, p in enumerate(case.plies):
        if p.stage > n_stages:
            raise CaseError(file, f"plies[{i}].stage", f"stage {p.stage} is not defined",
                            f"1..{n_stages} (one [[process.stages]] entry per stage)")
        if p.material not in materials:
            raise CaseError(file, f"plies[{i}].material", f"unknown material {p.material!r}",
                            ", ".join(materials) or "a name defined under [materials]")
    for i, t in enumerate(case.tools):
        for k in t.layers or ():
            if not 0 <= k < len(case.plies):
                raise CaseError(file, f"tools[{i}].layers", f"no ply with index {k}",
                                f"0..{len(case.plies) - 1} (plies listed bottom to top)")
    if case.process.stroke_tool not in names:
        raise CaseError(file, "process.stroke_tool", f"no tool named {case.process.stroke_tool!r}",
                        ", ".join(names))
    st = case.tools[names.index(case.process.stroke_tool)]
    if st.motion.control != "displacement":
        raise CaseError(file, "process.stroke_tool", "the stroke tool must be displacement-controlled",
                        "a tool with motion.control = 'displacement'")
    if st.motion.travel_table is not None and max(st.motion.travel_table.y) < case.process.stroke_mm - 1e-9:
        raise CaseError(file, f"tools[{names.index(st.name)}].motion.travel_table",
                        f"the table never reaches the stroke of {case.process.stroke_mm} mm",
                        f"max travel >= process.stroke_mm = {case.process.stroke_mm}")
    for i, (t, s) in enumerate(zip(case.tools, shapes)):
        object.__setattr__(case.tools[i], "shape", s)
    # interface laws and temperature field (issue 4): schemas live in case_interfaces
    from drape_fenicsx.case_interfaces import validate_interface, validate_temperature

    for i, t in enumerate(case.tools):
        if t.interface is not None:
            validate_interface(t.interface, f"tools[{i}].interface", file, friction=t.friction)
    if case.temperature is not None:
        validate_temperature(case.temperature, "temperature", file)
    if case.interfaces.ply_ply is not None:
        validate_interface(case.interfaces.ply_ply, "interfaces.ply_ply", file)
    return case, materials
from drape_fenicsx import case_materials  # noqa: E402,F401  (registers UD, NCF, rubber)
from drape_fenicsx.tooling import case_shapes  # noqa: E402,F401
