"""Case-file interface laws: ``[tools.interface]`` of a tool and ``[interfaces.ply_ply]`` of a stack.

One spec per ``law`` (``InterfaceSpec``), either from a named preset of its source
(``preset = ...``, any key overrides the preset) or with all its parameters, optionally
wrapped by an orientation factor and/or tack::

    [[tools]]
    name = "holder"
    shape = { ... }
    interface = { law = "cross_coulomb", preset = "135 mPas" }

    [tools.interface.orientation]     # the wet-moulding paper: -30 % at +-45 deg relative fibre angle
    relative_angle_deg = 45.0

    [tools.interface.tack]            # tension up to a strength, then debonding
    strength_MPa = 0.005
    opening_mm = 0.1

===================  ======================================  =========================================
law                  class (``forms/interface_laws.py``)     presets
===================  ======================================  =========================================
``coulomb``          ``PenaltyCoulomb`` (mu or mu(T))        -
``coulomb_table``    ``TableCoulomb`` (fibre placement)      fibre_placement_placeholder(_calibrated)
``penalty_polymer``  ``PenaltyPolymer`` (fibre placement)    fibre_placement_placeholder
``ply_ply_binder``   ``PenaltyCoulombPolymer`` (fibre pl.)   fibre_placement_placeholder(_full_pressure)
``hersey``           ``HerseyLubricated`` (thermoforming)    thermoforming_peek_placeholder
``cross_coulomb``    ``CrossCoulombAdhesion`` (wet moulding) dry, 20 mPas, 135 mPas, 250 mPas
===================  ======================================  =========================================

The sources are the fibre-placement, thermoforming and wet-moulding papers (titles in DEVELOPING.md).
A parameter "or table over T" is a number or ``{ temperature_C = [...], values = [...] }``.
A tool with an ``interface`` must not also set ``friction`` (the law replaces it).

A tool with an ``interface`` must not also set ``friction`` (the law replaces it).
``spec.build()`` returns the law object; validation errors are ``CaseError`` s naming the key.
"""

from __future__ import annotations

from typing import ClassVar, Literal

from pydantic import Field, model_validator

from drape_fenicsx.case.base import Strict, allowed, check_table, tagged


# ----------------------------------------------------------------------------- parameters
class TemperatureTableSpec(Strict):
    temperature_C: list[float] = Field(min_length=2, **allowed("at least 2 strictly increasing temperatures"))
    values: list[float] = Field(min_length=2, **allowed("one value per temperature"))

    @model_validator(mode="after")
    def _check(self):
        check_table(self.temperature_C, self.values, ("temperature_C", "values"))
        return self

    def build(self):
        from drape_fenicsx.tables import Table1D

        return Table1D(tuple(self.temperature_C), tuple(self.values))


Param = float | TemperatureTableSpec


def _value(v):
    return v.build() if isinstance(v, TemperatureTableSpec) else v


class LawSpec(Strict):
    """Base of the interface specs: ``law``, optional ``preset``, the optional ``orientation`` and
    ``tack`` wrappers; ``MAP`` case key -> keyword of the law class."""

    preset: str | None = Field(None, **allowed("a preset name of the law"))
    orientation: "OrientationSpec | None" = Field(None, **allowed("factor on the shear stress by relative fibre angle"))
    tack: "TackSpec | None" = Field(None, **allowed("tension up to a strength, then debonding"))
    MAP: ClassVar[dict] = {}
    REQUIRED: ClassVar[tuple] = ()

    @classmethod
    def law_class(cls):
        raise NotImplementedError

    @model_validator(mode="after")
    def _preset_or_complete(self):
        law = self.law_class()
        if self.preset is not None:
            from drape_fenicsx.forms.interface_laws import _preset_key

            if _preset_key(self.preset) not in {_preset_key(k) for k in law.PRESETS}:
                raise ValueError(f"unknown preset {self.preset!r} (presets: {', '.join(law.PRESETS) or 'none'})")
        else:
            missing = [k for k in self.REQUIRED if getattr(self, k) is None]
            if missing:
                raise ValueError(f"without a preset give all parameters; missing: {', '.join(missing)}")
        return self

    @model_validator(mode="after")
    def _builds(self):
        try:
            self.build()  # values the spec cannot see alone (e.g. table shapes) fail here
        except (ValueError, KeyError) as err:
            raise ValueError(str(err).strip("'\"")) from None
        return self

    def kwargs(self) -> dict:
        return {arg: _value(getattr(self, key)) for key, arg in self.MAP.items() if getattr(self, key) is not None}

    def build(self):
        return self.wrapped(self.base_law())

    def base_law(self):
        law = self.law_class()
        kw = self.kwargs()
        return law.preset(self.preset, **kw) if self.preset is not None else law(**kw)

    def wrapped(self, law):
        """``law`` with the orientation factor and tack of this table around it."""
        if self.orientation is not None:
            law = self.orientation.build(law)
        if self.tack is not None:
            law = self.tack.build(law)
        return law


class CoulombSpec(LawSpec):
    law: Literal["coulomb"]
    mu: Param | None = Field(None, **allowed("Coulomb coefficient >= 0, or a table over temperature"))
    MAP: ClassVar[dict] = {"mu": "mu"}
    REQUIRED: ClassVar[tuple] = ("mu",)

    @classmethod
    def law_class(cls):
        from drape_fenicsx.forms.interface_laws import PenaltyCoulomb

        return PenaltyCoulomb


class CoulombTableSpec(LawSpec):
    law: Literal["coulomb_table"]
    temperatures_C: list[float] | None = Field(None, min_length=1, **allowed("increasing temperatures (deg C)"))
    speeds_mm_s: list[float] | None = Field(None, min_length=1, **allowed("increasing slip rates > 0 mm/s"))
    mu: list[list[float]] | None = Field(None, **allowed("one row per temperature, one column per speed"))
    scale: float | None = Field(None, ge=0, **allowed(">= 0 (calibration factor)"))
    MAP: ClassVar[dict] = {"temperatures_C": "temperatures_C", "speeds_mm_s": "speeds_mm_s", "mu": "mu",
                           "scale": "scale"}
    REQUIRED: ClassVar[tuple] = ("temperatures_C", "speeds_mm_s", "mu")

    def kwargs(self):
        kw = super().kwargs()
        for k in ("temperatures_C", "speeds_mm_s"):
            if k in kw:
                kw[k] = tuple(kw[k])
        if "mu" in kw:
            kw["mu"] = tuple(tuple(r) for r in kw["mu"])
        return kw

    @classmethod
    def law_class(cls):
        from drape_fenicsx.forms.interface_laws import TableCoulomb

        return TableCoulomb


class PolymerParams(Strict):
    tau0_MPa: Param | None = Field(None, **allowed(">= 0 MPa, or a table over temperature"))
    a: Param | None = Field(None, **allowed("MPa^-b, or a table over temperature"))
    p0_MPa: float | None = Field(None, ge=0, **allowed(">= 0 MPa (> 0 when b < 1)"))
    b: float | None = Field(None, ge=0, **allowed(">= 0"))
    film_thickness_mm: float | None = Field(None, gt=0, **allowed("> 0 mm"))
    eta0_MPa_s: Param | None = Field(None, **allowed("> 0 MPa s, or a table over temperature"))
    C_s: float | None = Field(None, ge=0, **allowed(">= 0 s"))
    n: float | None = Field(None, **allowed("power-law index (-)"))
    MAP: ClassVar[dict] = {"tau0_MPa": "tau0", "a": "a", "p0_MPa": "p0", "b": "b", "film_thickness_mm": "h",
                           "eta0_MPa_s": "eta0", "C_s": "C", "n": "n"}


class PenaltyPolymerSpec(LawSpec, PolymerParams):
    law: Literal["penalty_polymer"]
    MAP: ClassVar[dict] = PolymerParams.MAP
    REQUIRED: ClassVar[tuple] = tuple(PolymerParams.MAP)

    @classmethod
    def law_class(cls):
        from drape_fenicsx.forms.interface_laws import PenaltyPolymer

        return PenaltyPolymer


class PlyPlyBinderSpec(LawSpec):
    law: Literal["ply_ply_binder"]
    mu: Param | None = Field(None, **allowed("Coulomb coefficient of the penalty-Coulomb part"))
    polymer: PolymerParams | None = Field(None, **allowed("parameters of the penalty-polymer part"))
    pressure_shares: tuple[float, float] | None = Field(
        None, **allowed("[coulomb, polymer] shares of the pressure, >= 0 (the fibre-placement paper: [0.5, 0.5])"))
    REQUIRED: ClassVar[tuple] = ("mu", "polymer")

    @model_validator(mode="after")
    def _shares(self):
        if self.pressure_shares is not None and min(self.pressure_shares) < 0:
            raise ValueError("pressure_shares must be >= 0")
        if self.preset is None and self.polymer is not None:
            missing = [k for k in PolymerParams.MAP if getattr(self.polymer, k) is None]
            if missing:
                raise ValueError(f"without a preset give all polymer parameters; missing: {', '.join(missing)}")
        return self

    @classmethod
    def law_class(cls):
        from drape_fenicsx.forms.interface_laws import PenaltyCoulombPolymer

        return PenaltyCoulombPolymer

    def base_law(self):
        from dataclasses import replace

        from drape_fenicsx.forms.interface_laws import PenaltyCoulomb, PenaltyCoulombPolymer, PenaltyPolymer

        base = PenaltyCoulombPolymer.preset(self.preset) if self.preset is not None else None
        coulomb = base.coulomb if base else PenaltyCoulomb()
        polymer = base.polymer if base else PenaltyPolymer()
        if self.mu is not None:
            coulomb = replace(coulomb, mu=_value(self.mu))
        if self.polymer is not None:
            kw = {arg: _value(getattr(self.polymer, key)) for key, arg in PolymerParams.MAP.items()
                  if getattr(self.polymer, key) is not None}
            polymer = replace(polymer, **kw)
        shares = tuple(self.pressure_shares) if self.pressure_shares is not None else (
            base.shares if base else (0.5, 0.5))
        return PenaltyCoulombPolymer(coulomb, polymer, shares)


class HerseySpec(LawSpec):
    law: Literal["hersey"]
    C1_mm2: float | None = Field(None, ge=0, **allowed(">= 0 mm^2 (the thermoforming paper eq. 10, force form)"))
    C2: float | None = Field(None, ge=0, **allowed(">= 0"))
    test_area_mm2: float | None = Field(None, gt=0, **allowed("> 0 mm^2: contact area of the pull-out test of C1"))
    eta_ref_MPa_s: float | None = Field(None, gt=0, **allowed("> 0 MPa s at T_ref_C"))
    deta_dT_MPa_s_per_C: float | None = Field(None, **allowed("MPa s per deg C (linear in T)"))
    T_ref_C: float | None = None
    eta_min_MPa_s: float | None = Field(None, gt=0, **allowed("> 0 MPa s (floor of the linear law)"))
    MAP: ClassVar[dict] = {k: k for k in ("C1_mm2", "C2", "test_area_mm2", "eta_ref_MPa_s", "deta_dT_MPa_s_per_C",
                                          "T_ref_C", "eta_min_MPa_s")}
    REQUIRED: ClassVar[tuple] = ("C1_mm2", "C2", "test_area_mm2", "eta_ref_MPa_s", "deta_dT_MPa_s_per_C", "T_ref_C")

    @classmethod
    def law_class(cls):
        from drape_fenicsx.forms.interface_laws import HerseyLubricated

        return HerseyLubricated


class CrossCoulombSpec(LawSpec):
    law: Literal["cross_coulomb"]
    mu: Param | None = Field(None, **allowed(">= 0, or a table over temperature"))
    eta0_MPa_s_per_mm: Param | None = Field(None, **allowed("> 0 MPa s/mm (Table 1 'MPas/mm')"))
    eta_inf_MPa_s_per_mm: Param | None = Field(None, **allowed("> 0 MPa s/mm"))
    m: float | None = Field(None, ge=0, **allowed(">= 0 (s/mm)^(1-n)"))
    n: float | None = None
    c_n_penetration_N_mm3: float | None = Field(None, gt=0, **allowed("> 0 N/mm^3 (default: the model penalty)"))
    c_n_tension_N_mm3: float | None = Field(None, ge=0, **allowed(">= 0 N/mm^3"))
    xi3_max_mm: float | None = Field(None, ge=0, **allowed(">= 0 mm (adhesion range)"))
    d_n_Ns_mm3: float | None = Field(None, ge=0, **allowed(">= 0 N s/mm^3"))
    c_T_N_mm3: float | None = Field(None, gt=0, **allowed("> 0 N/mm^3 (default: the model's eps regularisation)"))
    d_T_Ns_mm3: float | None = Field(None, ge=0, **allowed(">= 0 N s/mm^3"))
    viscous_term: Literal["rate", "stress"] | None = Field(
        None, **allowed("'rate' (eta(r) r, eta in MPa s/mm) or 'stress' (eta(r) added as MPa)"))
    MAP: ClassVar[dict] = {"mu": "mu", "eta0_MPa_s_per_mm": "eta0", "eta_inf_MPa_s_per_mm": "eta_inf", "m": "m",
                           "n": "n", "c_n_penetration_N_mm3": "c_n_penetration", "c_n_tension_N_mm3": "c_n_tension",
                           "xi3_max_mm": "xi3_max", "d_n_Ns_mm3": "d_n", "c_T_N_mm3": "c_T", "d_T_Ns_mm3": "d_T",
                           "viscous_term": "viscous_term"}
    REQUIRED: ClassVar[tuple] = ("mu", "eta0_MPa_s_per_mm", "eta_inf_MPa_s_per_mm", "m", "n")

    @classmethod
    def law_class(cls):
        from drape_fenicsx.forms.interface_laws import CrossCoulombAdhesion

        return CrossCoulombAdhesion


class FactorTableSpec(Strict):
    angle_deg: list[float] = Field(min_length=2, **allowed("increasing relative angles in [0, period/2] deg"))
    factor: list[float] = Field(min_length=2, **allowed("factors >= 0, one per angle"))

    @model_validator(mode="after")
    def _check(self):
        if len(self.angle_deg) != len(self.factor) or any(b <= a for a, b in zip(self.angle_deg, self.angle_deg[1:])):
            raise ValueError("angle_deg must increase and match factor in length")
        if min(self.factor) < 0:
            raise ValueError("factors must be >= 0")
        return self


class OrientationSpec(Strict):
    relative_angle_deg: float = Field(**allowed("relative fibre angle across the interface (deg)"))
    reduction: float = Field(0.3, ge=0, lt=1, **allowed("0 <= reduction < 1 (the wet-moulding paper: 0.3 at 45 deg)"))
    factor_table: FactorTableSpec | None = None
    period_deg: Literal[90.0, 180.0] = Field(90.0, **allowed("90 (biaxial plies) or 180 (UD)"))

    def build(self, law):
        from drape_fenicsx.forms.interface_laws import OrientationDependent

        table = None
        if self.factor_table is not None:
            from drape_fenicsx.tables import Table1D

            table = Table1D(tuple(self.factor_table.angle_deg), tuple(self.factor_table.factor))
        return OrientationDependent(law, relative_angle_deg=self.relative_angle_deg, reduction=self.reduction,
                                    factor_table=table, period_deg=float(self.period_deg))


class TackSpec(Strict):
    preset: str | None = Field(None, **allowed("fibre_placement_binder_placeholder"))
    strength_MPa: float | None = Field(None, ge=0, **allowed(">= 0 MPa (maximum tension)"))
    opening_mm: float | None = Field(None, gt=0, **allowed("> 0 mm (separation at full debonding)"))
    stiffness_N_mm3: float | None = Field(None, gt=0, **allowed("> 0 N/mm^3 (default: the model penalty)"))

    @model_validator(mode="after")
    def _check(self):
        from drape_fenicsx.forms.interface_laws import Tack, _preset_key

        if self.preset is not None and _preset_key(self.preset) not in {_preset_key(k) for k in Tack.PRESETS}:
            raise ValueError(f"unknown preset {self.preset!r} (presets: {', '.join(Tack.PRESETS)})")
        if self.preset is None and (self.strength_MPa is None or self.opening_mm is None):
            raise ValueError("without a preset give strength_MPa and opening_mm")
        if self.stiffness_N_mm3 is not None and self.strength_MPa is not None and self.opening_mm is not None \
                and self.strength_MPa / self.stiffness_N_mm3 >= self.opening_mm:
            raise ValueError("strength_MPa / stiffness_N_mm3 must be smaller than opening_mm")
        return self

    def build(self, law):
        from drape_fenicsx.forms.interface_laws import Tack

        kw = {k: getattr(self, k) for k in ("strength_MPa", "opening_mm", "stiffness_N_mm3") if getattr(self, k) is not None}
        return Tack.preset(self.preset, base=law, **kw) if self.preset is not None else Tack(base=law, **kw)


InterfaceSpec = tagged("interface law", (CoulombSpec, CoulombTableSpec, PenaltyPolymerSpec, PlyPlyBinderSpec,
                                         HerseySpec, CrossCoulombSpec), key="law")
for _spec in (LawSpec, CoulombSpec, CoulombTableSpec, PenaltyPolymerSpec, PlyPlyBinderSpec, HerseySpec,
              CrossCoulombSpec):
    _spec.model_rebuild()
