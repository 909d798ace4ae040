"""The case-file schema: ``Case`` and its tables (units in every key: mm, N, s, MPa, deg C).

See ``demos/hemisphere.toml`` for a complete, commented example. Materials, shapes, interface
laws and temperature fields are tagged unions of their own modules; the checks that relate
tables to each other (a ply's material exists, the stroke tool moves, ...) are in
``drape_fenicsx.case.loader``, which every case goes through.
"""

from __future__ import annotations

import math
from typing import Literal

from pydantic import Field, PrivateAttr, ValidationInfo, field_validator, model_validator

from drape_fenicsx.case.base import UNITS, Point2, Strict, TableSpec, Vec3, allowed, context_file, resolve_path
from drape_fenicsx.case.interfaces import InterfaceSpec
from drape_fenicsx.case.materials import MaterialSpec
from drape_fenicsx.case.shapes import ShapeSpec
from drape_fenicsx.case.temperature import TemperatureSpec


MAX_CELLS = 4e6  # elements of one blank mesh (a guard against unit typos)


class MeshSpec(Strict):
    kind: Literal["rectangle", "polygon"] = "rectangle"
    size_x_mm: float | None = Field(None, gt=0, **allowed("> 0 mm (rectangle)"))
    size_y_mm: float | None = Field(None, gt=0, **allowed("> 0 mm (rectangle)"))
    outline_mm: list[Point2] | None = Field(None, min_length=3, **allowed("closed polygon, >= 3 (x, y) vertices"))
    element_size_mm: float = Field(5.0, gt=0, **allowed("> 0 mm and <= the blank size"))
    center_mm: tuple[float, float] = (0.0, 0.0)
    stack_bottom_z_mm: float | None = Field(None, **allowed("z of the underside of the stack; default -t_total/2"))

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
    thickness_mm: float = Field(gt=0, le=50, **allowed("0 < thickness <= 50 mm"))
    fibre_angles_deg: list[float] = Field(default=[0.0, 90.0], min_length=1, max_length=2,
                                          **allowed("one (UD) or two angles in degrees"))
    areal_weight_g_m2: float = Field(0.0, ge=0, **allowed(">= 0 g/m^2"))
    z_mm: float = 0.0
    outline_mm: list[Point2] | None = Field(None, min_length=3,
                                            **allowed("patch outline (polygon, >= 3 vertices); default the blank"))
    stage: int = Field(1, ge=1, **allowed("integer >= 1: sequential forming sub-stack"))

    @model_validator(mode="after")
    def _check(self):
        a = self.fibre_angles_deg
        if len(a) == 2 and abs(math.sin(math.radians(a[1] - a[0]))) < 1e-3:
            raise ValueError("the two fibre directions must not be parallel")
        return self


class MotionSpec(Strict):
    control: Literal["fixed", "displacement", "force"] = "fixed"
    direction: Vec3 = (0.0, 0.0, -1.0)
    speed_mm_s: float | None = Field(None, gt=0, **allowed("> 0 mm/s"))
    start_s: float = Field(0.0, ge=0, **allowed(">= 0 s (also delays a travel_table: a stamp's start)"))
    travel_mm: float | None = Field(None, gt=0, **allowed("> 0 mm (default: the process stroke)"))
    travel_table: TableSpec | None = Field(None, **allowed("x: time s, y: travel mm"))
    force_N: float | None = Field(None, gt=0, **allowed("> 0 N"))
    force_table: TableSpec | None = Field(None, **allowed("x: time s, y: force N (> 0)"))
    max_travel_mm: float = Field(50.0, gt=0, **allowed("> 0 mm"))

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
    shape: ShapeSpec
    motion: MotionSpec = MotionSpec()
    friction: float = Field(0.0, ge=0, le=2, **allowed("0 <= Coulomb coefficient <= 2"))
    penalty_N_mm3: float | None = Field(None, gt=0, **allowed("> 0 N/mm^3 (default: automatic)"))
    # the interface law of this tool (drape_fenicsx.case.interfaces); default Coulomb(friction)
    interface: InterfaceSpec | None = Field(None, **allowed("{ law = ..., preset = ... }, see drape_fenicsx.case.interfaces"))
    # layers of the stack the tool acts on (e.g. foam guiding a diaphragm); default all
    layers: list[int] | None = Field(None, min_length=1, **allowed("ply indices 0..n_plies-1 (bottom = 0)"))

    @field_validator("interface")
    @classmethod
    def _law_or_friction(cls, v, info: ValidationInfo):
        if v is not None and info.data.get("friction"):
            raise ValueError("give either friction or interface, not both (remove friction: the interface law "
                             "replaces it)")
        return v

    def build(self, stroke_mm: float):
        """The ``Tool``; a displacement-controlled tool without a travel goes ``stroke_mm``."""
        from drape_fenicsx.tables import Table1D
        from drape_fenicsx.tools import Tool, constant_speed_travel

        m = self.motion
        travel = force = None
        if m.control == "displacement":
            if m.travel_table is not None and m.travel_table.y[0] == 0.0:
                # a stamp profile (drape_fenicsx.processes.stamps): delayed by start_s, held at its end
                from drape_fenicsx.processes.stamps import stamp_travel_table

                travel = stamp_travel_table(m.travel_table.x, m.travel_table.y, m.start_s)
            elif m.travel_table is not None:
                travel = m.travel_table.build()
            else:
                travel = constant_speed_travel(m.speed_mm_s, m.start_s, m.travel_mm or stroke_mm)
        elif m.control == "force":
            force = m.force_table.build() if m.force_table is not None else Table1D((0.0, 1e12), (m.force_N, m.force_N))
        return Tool(self.name, self.shape.build(), tuple(m.direction), m.control, travel, force,
                    friction=self.friction, penalty=self.penalty_N_mm3, max_travel=m.max_travel_mm,
                    interface=None if self.interface is None else self.interface.build(),  # None: Coulomb(friction)
                    layers=None if self.layers is None else tuple(self.layers))


class StageSpec(Strict):
    start_s: float = Field(ge=0, **allowed(">= 0 s: time at which the plies of this stage join the run"))


class InterfacesSpec(Strict):
    """Ply-ply interfaces of a stack: Coulomb friction or an interface law (drape_fenicsx.case.interfaces)."""

    ply_ply_friction: float = Field(0.2, ge=0, le=2, **allowed("0 <= Coulomb coefficient <= 2"))
    ply_ply: InterfaceSpec | None = Field(None, **allowed("{ law = ..., preset = ... }, see drape_fenicsx.case.interfaces"))

    def build(self):
        """The ply-ply interface law (Coulomb with ``ply_ply_friction`` unless a law is given)."""
        if self.ply_ply is not None:
            return self.ply_ply.build()
        from drape_fenicsx.forms.contact import Coulomb

        return Coulomb(self.ply_ply_friction)


class ProcessSpec(Strict):
    stroke_mm: float = Field(gt=0, le=1000, **allowed("0 < stroke <= 1000 mm"))
    stroke_tool: str
    gravity: bool = True
    gravity_mm_s2: Vec3 = (0.0, 0.0, -9810.0)
    end_time_s: float | None = Field(None, gt=0, **allowed("> 0 s (default: when the stroke tool reaches the stroke)"))
    # a press with a force (tonnage) limit: the stroke ends early, and the run there, once the
    # stroke tool's press force reaches this (an increment's force; explicit: the mean over a
    # tenth of an output interval)
    stroke_force_limit_N: float | None = Field(None, gt=0, le=1e7, **allowed(
        "0 < force <= 1e7 N (default: none, the full stroke)"))
    stages: list[StageSpec] = Field(default=[], **allowed("one entry per sequential forming stage (stage 1 first)"))


class ExplicitSpec(Strict):
    """Settings of the explicit dynamic driver (``[solver] scheme = "explicit"``)."""

    mass_scaling: float | None = Field(None, ge=1, le=1e8, **allowed(
        "1 <= factor <= 1e8 (areal mass x factor; default: [solver] mass_scaling, else 1000)"))
    time_step_safety: float = Field(0.9, gt=0, le=1, **allowed("0 < factor <= 1 (of the stable step bound)"))
    contact_damping_ratio: float = Field(0.2, ge=0, le=1, **allowed("0 <= fraction of critical damping <= 1"))
    output_rows: int = Field(100, ge=2, le=100000, **allowed("2 to 100000 history rows over the run"))
    stable_step_every: int = Field(200, ge=1, le=100000, **allowed("1 to 100000 steps between stable-step updates"))
    screening_margin_mm: float = Field(0.25, gt=0, le=50, **allowed("0 < margin <= 50 mm"))
    # Newton (the implicit solver) for one increment at rest: at the start (settle under gravity and
    # the holders), and at the end (the trust check; its state becomes the result)
    initial_equilibrium: bool = True
    equilibrium_check: bool = True
    equilibrium_increment_s: float = Field(0.01, gt=0, le=10, **allowed("0 < dt <= 10 s"))
    # when Newton (and its two cut-backs) fails at the end: a continuation in pseudo time with at
    # most this many Newton iterations in all (0: none)
    equilibrium_continuation_iterations: int = Field(400, ge=0, le=100000, **allowed(
        "0 to 100000 Newton iterations (0: no continuation)"))


class SolverSpec(Strict):
    # implicit: Newton (SNES) in adaptive increments, the reference; explicit: central differences
    scheme: Literal["implicit", "explicit"] = "implicit"
    explicit: ExplicitSpec = ExplicitSpec()
    initial_increment_s: float = Field(0.1, gt=0, **allowed("> 0 s"))
    min_increment_s: float = Field(1e-4, gt=0, **allowed("> 0 s and <= initial_increment_s"))
    max_increment_s: float = Field(0.25, gt=0, **allowed(">= initial_increment_s"))
    damping_Ns_per_mm3: float = Field(1e-6, ge=0, **allowed(">= 0 N s/mm^3"))
    # inertia of the areal mass times this factor (0 = quasi-static, no inertia term)
    mass_scaling: float = Field(0.0, ge=0, le=1e6, **allowed("0 <= factor <= 1e6"))
    friction_regularisation_mm: float = Field(0.01, gt=0, le=1, **allowed("0 < eps <= 1 mm"))
    # slip-rate form (mm/s): eps = v_eps * dt, friction independent of the step size; when
    # given it replaces friction_regularisation_mm (see drape_fenicsx.model.FormingModel)
    friction_regularisation_mm_s: float | None = Field(None, gt=0, le=1000, **allowed("0 < v_eps <= 1000 mm/s"))
    penalty_factor: float = Field(0.1, gt=0, le=100, **allowed("0 < alpha <= 100"))
    friction_model: Literal["regularised", "return_mapping"] = "regularised"
    # relaxed convergence after stagnation (drape_fenicsx.solver.FormingSolver._convergence_test)
    relaxed_residual_N: float = Field(1e-3, ge=0, le=1, **allowed("0 <= residual 2-norm <= 1 N (0 disables)"))
    relaxed_after_iterations: int = Field(8, ge=1, le=100, **allowed("1 to 100 Newton iterations"))
    # true: every LU (Newton, the explicit run's equilibrium checks, preheating) by SuperLU_DIST,
    # so that runs on several ranks give identical results run to run; MUMPS (false, faster)
    # factorises with dynamic scheduling and two runs differ at round-off, then by their paths
    reproducible: bool = False
    petsc_options: dict[str, str | int | float | bool | None] = {}

    @model_validator(mode="after")
    def _check(self):
        package = self.petsc_options.get("pc_factor_mat_solver_type")
        if self.reproducible and package not in (None, "superlu_dist"):
            raise ValueError(f"reproducible = true uses the LU package superlu_dist; petsc_options sets "
                             f"pc_factor_mat_solver_type = {package!r} (remove one of the two)")
        if self.min_increment_s > self.initial_increment_s:
            raise ValueError("min_increment_s must be <= initial_increment_s")
        if self.max_increment_s < self.initial_increment_s:
            raise ValueError("max_increment_s must be >= initial_increment_s")
        return self


class OutputSpec(Strict):
    directory: str | None = Field(None, **allowed("path relative to the case file; default results/<name> next to it"))
    every: int = Field(1, ge=1, **allowed("integer >= 1 (increments between field outputs)"))
    checkpoint_every: int = Field(0, ge=0, le=1_000_000,
                                  **allowed("integer >= 0 (increments between restart checkpoints; 0 = none)"))
    png: bool = True
    vtx: bool = True

    @field_validator("directory")
    @classmethod
    def _relative_to_case(cls, v, info: ValidationInfo):
        return None if v is None else resolve_path(v, context_file(info))


class Case(Strict):
    name: str = Field("case", min_length=1, max_length=200,
                      **allowed("a folder name: no path separators (/ \\), not '.' or '..', no control characters"))
    units: Literal["mm-N-s-MPa-degC"] = UNITS
    mesh: MeshSpec
    materials: dict[str, MaterialSpec]
    plies: list[PlySpec] = Field(min_length=1, max_length=64, **allowed("1 to 64 plies, listed bottom to top"))
    interfaces: InterfacesSpec = InterfacesSpec()
    tools: list[ToolSpec] = Field(min_length=1)
    process: ProcessSpec
    solver: SolverSpec = SolverSpec()
    output: OutputSpec = OutputSpec()
    temperature: TemperatureSpec | None = Field(None, **allowed("kind = uniform | centre_to_edge | csv | preheat"))
    # what a calibration found about its test ([characterisation.<name>] of a pasted material card,
    # drape_fenicsx.calibration.card): carried along, not used by a forming run
    characterisation: dict[str, dict] | None = Field(None, **allowed("[characterisation.<material>] tables of a "
                                                                     "material card (drape calibrate)"))

    # the file the case was read from (relative paths of the case resolve against it)
    _file: str | None = PrivateAttr(None)

    @field_validator("name")
    @classmethod
    def _folder_name(cls, v):
        # the name is the default results folder results/<name>: it must stay inside results/
        if any(c in v for c in "/\\") or v.strip() in (".", "..") or any(ord(c) < 32 for c in v) or v != v.strip():
            raise ValueError(f"{v!r} is not a folder name (no / or \\, not . or .., no control characters or "
                             "leading / trailing spaces)")
        return v

    @property
    def file(self) -> str | None:
        return self._file

    def tool(self, name: str) -> ToolSpec:
        """The ``[[tools]]`` entry called ``name``."""
        for t in self.tools:
            if t.name == name:
                return t
        raise KeyError(name)

    def updated(self, changes: dict) -> "Case":
        """A copy with ``changes`` applied and validated like the file (``CaseError`` names the key).

        Keys are dotted paths in case-file spelling: ``"mesh.element_size_mm"``,
        ``"tools.punch.motion.speed_mm_s"`` (a list entry by its ``name``, or by index:
        ``"plies.0.thickness_mm"``), ``"temperature"`` (a whole table, or None to remove it).
        """
        from drape_fenicsx.case.loader import parse_case

        data = self.model_dump(mode="python", exclude_none=True)
        for key, value in changes.items():
            _set_dotted(data, key, _plain(value), self._file)
        return parse_case(data, self._file)


def _plain(value):
    """Spec objects (or lists / tables of them) as the tables they were read from."""
    from pydantic import BaseModel

    if isinstance(value, BaseModel):
        return value.model_dump(mode="python", exclude_none=True)
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    return value


def _set_dotted(data: dict, key: str, value, file):
    from drape_fenicsx.errors import CaseError

    parts = key.split(".")
    node = data
    for i, part in enumerate(parts):
        last = i == len(parts) - 1
        if isinstance(node, list):
            names = [item.get("name") if isinstance(item, dict) else None for item in node]
            if part.isdigit() and int(part) < len(node):
                idx = int(part)
            elif part in names:
                idx = names.index(part)
            else:
                raise CaseError(file, key, f"no entry {part!r}", ", ".join(n for n in names if n) or "an index")
            if last:
                node[idx] = value
            else:
                node = node[idx]
            continue
        if not isinstance(node, dict):
            raise CaseError(file, key, f"{'.'.join(parts[:i])} is not a table")
        if last:
            if value is None:
                node.pop(part, None)
            else:
                node[part] = value
        else:
            node = node.setdefault(part, {})
