"""Case-file temperature field of the blank: the top-level ``[temperature]`` table (deg C).

    [temperature]
    kind = "uniform"            # value_C = 160
    kind = "centre_to_edge"     # centre_C = 375, edge_C = 320, exponent = 2
    kind = "csv"                # file = "blank_T.csv" (x_mm, y_mm, T_C; relative to the case file)
    kind = "preheat"            # transient conduction + convection of the stack, see PreheatSpec

``spec.build(blank, case_file)`` returns the field (a number or a P1 Function on the blank's
mesh); ``apply(spec, blank, case_file)`` makes it the blank's temperature before the model's
forms are built (``drape_fenicsx.thermal``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field, ValidationInfo, model_validator

from drape_fenicsx.case.base import Strict, allowed, tagged


def resolve(name: str, case_file) -> Path:
    """A path of a case file: absolute, or relative to the case file's folder."""
    p = Path(name)
    return p if p.is_absolute() or case_file is None else Path(case_file).resolve().parent / p


class UniformTemperatureSpec(Strict):
    kind: Literal["uniform"]
    value_C: float = Field(ge=-273.15, le=1000, **allowed("-273.15 .. 1000 deg C"))

    def build(self, blank, case_file=None):
        return self.value_C


class CentreToEdgeSpec(Strict):
    kind: Literal["centre_to_edge"]
    centre_C: float = Field(ge=-273.15, le=1000, **allowed("deg C"))
    edge_C: float = Field(ge=-273.15, le=1000, **allowed("deg C"))
    exponent: float = Field(2.0, gt=0, **allowed("> 0 (2: parabolic)"))
    centre_mm: tuple[float, float] | None = Field(None, **allowed("default: centre of the blank"))

    def build(self, blank, case_file=None):
        from drape_fenicsx import thermal

        return thermal.centre_to_edge(blank, self.centre_C, self.edge_C, self.centre_mm, self.exponent)


class CsvTemperatureSpec(Strict):
    kind: Literal["csv"]
    file: str = Field(min_length=1, **allowed("CSV of x_mm, y_mm, T_C (relative to the case file)"))

    @model_validator(mode="after")
    def _exists(self, info: ValidationInfo):
        case_file = (info.context or {}).get("file")
        path = resolve(self.file, case_file)
        if not path.is_file():
            raise ValueError(f"temperature file {str(path)!r} not found "
                             "(an existing CSV file, relative to the case file)")
        from drape_fenicsx import thermal
        from drape_fenicsx.errors import CaseError

        try:  # read now (on every rank), so that drape check and the start of a run see its problems
            thermal.read_csv_points(path)
        except CaseError as err:
            raise ValueError(err.message) from None
        return self

    def build(self, blank, case_file=None):
        from drape_fenicsx import thermal

        return thermal.from_csv(blank, resolve(self.file, case_file))


class PhaseSpec(Strict):
    name: str = "phase"
    duration_s: float = Field(gt=0, **allowed("> 0 s"))
    T_top_C: float = 20.0
    T_bottom_C: float = 20.0
    T_edge_C: float = 20.0
    h_top_W_m2K: float = Field(10.0, ge=0, **allowed(">= 0 W/(m^2 K)"))
    h_bottom_W_m2K: float = Field(10.0, ge=0, **allowed(">= 0 W/(m^2 K)"))
    h_edge_W_m2K: float = Field(10.0, ge=0, **allowed(">= 0 W/(m^2 K)"))
    flux_top_W_m2: float = Field(0.0, ge=0, **allowed(">= 0 W/m^2 (absorbed)"))
    flux_bottom_W_m2: float = Field(0.0, ge=0, **allowed(">= 0 W/m^2 (absorbed)"))
    flux_edge_drop: float = Field(0.0, ge=0, le=1, **allowed(
        "0..1: emitter profile q (1 - drop s^2), s = 0 at the centre, 1 on the edge"))

    def build(self, centre, half):
        """The ``thermal.HeatingPhase`` of this table (fluxes profiled over the blank, centre and half sizes)."""
        from drape_fenicsx.thermal import HeatingPhase

        def flux(q):
            if self.flux_edge_drop == 0 or q == 0:
                return q

            def profile(x, y):
                import numpy as np

                s = np.maximum(np.abs(x - centre[0]) / half[0], np.abs(y - centre[1]) / half[1])
                return q * (1.0 - self.flux_edge_drop * np.clip(s, 0, 1) ** 2)

            return profile

        return HeatingPhase(self.duration_s, self.T_top_C, self.T_bottom_C, self.T_edge_C, self.h_top_W_m2K,
                            self.h_bottom_W_m2K, self.h_edge_W_m2K, flux(self.flux_top_W_m2),
                            flux(self.flux_bottom_W_m2), self.name)


class PreheatSpec(Strict):
    kind: Literal["preheat"]
    layers: int = Field(1, ge=1, le=200, **allowed("1 .. 200 layers through the stack"))
    ply_layer: int | None = Field(None, ge=0, **allowed("0 .. layers-1 (0 = bottom; default: the middle)"))
    layer_thickness_mm: float | None = Field(None, gt=0, **allowed("> 0 mm (default: the ply thickness)"))
    k_inplane_W_mK: float = Field(3.5, gt=0, **allowed("> 0 W/(m K)"))
    k_through_W_mK: float = Field(0.5, gt=0, **allowed("> 0 W/(m K)"))
    rho_kg_m3: float = Field(1600.0, gt=0, **allowed("> 0 kg/m^3"))
    c_J_kgK: float = Field(1100.0, gt=0, **allowed("> 0 J/(kg K)"))
    T_initial_C: float = 20.0
    theta: float = Field(0.5, ge=0.5, le=1.0, **allowed("0.5 (Crank-Nicolson) .. 1 (backward Euler)"))
    dt_s: float = Field(1.0, gt=0, **allowed("> 0 s"))
    phases: list[PhaseSpec] | None = Field(None, min_length=1, **allowed("heating / transfer stages"))
    example: Literal["ir_heating_and_transfer"] | None = Field(
        None, **allowed("'ir_heating_and_transfer': IR heating, then transfer (the thermoforming paper)"))

    @model_validator(mode="after")
    def _check(self):
        if (self.phases is None) == (self.example is None):
            raise ValueError("give exactly one of phases or example")
        if self.ply_layer is not None and self.ply_layer >= self.layers:
            raise ValueError("ply_layer must be < layers")
        return self

    def build(self, blank, case_file=None, lu_solver: str = "mumps"):
        from drape_fenicsx import thermal

        heat = thermal.Preheat(blank.mesh, self.layers, self.layer_thickness_mm or blank.thickness_max,
                               k_inplane_W_mK=self.k_inplane_W_mK, k_through_W_mK=self.k_through_W_mK,
                               rho_kg_m3=self.rho_kg_m3, c_J_kgK=self.c_J_kgK, T_initial_C=self.T_initial_C,
                               theta=self.theta, lu_solver=lu_solver)
        lo, hi = thermal._bbox(blank.mesh)
        centre, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
        if self.example == "ir_heating_and_transfer":
            phases = thermal.ir_heating_and_transfer_phases(float(max(half)), centre=tuple(centre))
        else:
            phases = [p.build(centre, half) for p in self.phases]
        heat.run(phases, self.dt_s)
        return heat.layer(self.ply_layer if self.ply_layer is not None else self.layers // 2)


TemperatureSpec = tagged("temperature kind", (UniformTemperatureSpec, CentreToEdgeSpec, CsvTemperatureSpec,
                                              PreheatSpec), key="kind")


def apply(spec, blank, case_file=None, lu_solver: str = "mumps"):
    """Set the blank's temperature from a ``[temperature]`` spec (None: leave it); returns the field.
    lu_solver: the LU package of a preheating solve (``[solver] reproducible``)."""
    if spec is None:
        return blank.temperature
    from drape_fenicsx import thermal

    field = spec.build(blank, case_file, lu_solver=lu_solver) if isinstance(spec, PreheatSpec) else \
        spec.build(blank, case_file)
    return thermal.set_temperature(blank, field)
