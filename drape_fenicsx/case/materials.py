"""Case-file material types: ``[materials.<name>]`` tables, one spec per ``type``.

=============================  ==========================================  =======================
type                           class                                       plies
=============================  ==========================================  =======================
``woven``                      ``materials.WovenFabric``                   two fibre angles
``woven_nonlinear_bending``    ``WovenFabric`` + ``bending_laws.NonlinearBending``  two fibre angles
``ud``                         ``materials_ud.UDPrepreg``                  one fibre angle
``ncf_ud``                     ``materials_ncf.UDNCF``                     one roving angle
``ncf_bd``                     ``materials_ncf.BDNCF``                     two roving angles
``neo_hookean``                ``materials_rubber.NeoHookeanMembrane``     any (isotropic)
``mooney_rivlin``              ``materials_rubber.MooneyRivlinMembrane``   any
``ogden``                      ``materials_rubber.OgdenMembrane``          any
=============================  ==========================================  =======================

Examples (TOML)::

    [materials.prepreg]
    type = "ud"
    fibre_tension = { stiffness_N_per_mm = 20000.0 }
    transverse_stiffness_N_per_mm = 2.0
    shear = { polynomial_N_per_mm = [0.05] }
    shear_viscosity = { eta0_Ns_per_mm = 0.01, time_constant_s = 1.0, n = 0.3 }
    bending = { D1_Nmm = 2.0, D2_Nmm = 0.02, viscosity_Nmm_s = 1.0 }

    [materials.binder]                       # the card ``drape calibrate`` writes for a bending fit
    type = "woven_nonlinear_bending"         # everything else as type = "woven"
    ...
    [materials.binder.bending]
    warp = { type = "softening", D0_Nmm = 119.0, D_inf_Nmm = 3.3, kappa_c_per_mm = 2.3e-3, sharpness = 4.0 }
    weft = { type = "table", curvature_per_mm = [0.0, 0.002, 0.02], moment_Nmm_per_mm = [0.0, 0.24, 0.39] }

    [materials.diaphragm]
    type = "ogden"
    preset = "meunier_silicone_x20"
    thickness_mm = 1.0

``spec.build(name)`` returns the material object.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from drape_fenicsx.case.base import Strict, TableSpec, allowed, tagged, tags_of


class TensionSpec(Strict):
    stiffness_N_per_mm: float = Field(gt=0, **allowed("> 0 N/mm (tension per unit width per unit strain)"))
    compression_factor: float = Field(0.01, ge=0, le=1, **allowed("0 <= factor <= 1"))
    table: TableSpec | None = Field(None, **allowed("x: engineering strain, y: tension N/mm"))


class ShearSpec(Strict):
    polynomial_N_per_mm: list[float] | None = Field(
        None, **allowed("coefficients c1..cn of tau = sum c_k |gamma|^k, gamma in rad, tau in N/mm"))
    table_deg: TableSpec | None = Field(None, **allowed("x: shear angle deg (>= 0), y: tau N/mm"))
    locking_angle_deg: float | None = Field(None, gt=0, lt=90, **allowed("0 < angle < 90 deg"))
    locking_stiffness_N_per_mm: float = Field(0.0, ge=0, **allowed(">= 0 N/mm per rad^2"))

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
    D1_Nmm: float = Field(gt=0, **allowed("> 0 N mm (bending stiffness per width, fibre 1)"))
    D2_Nmm: float = Field(gt=0, **allowed("> 0 N mm (fibre 2)"))
    D12_Nmm: float = Field(0.0, ge=0, **allowed(">= 0 N mm"))
    D66_Nmm: float | None = Field(None, gt=0, **allowed("> 0 N mm (twist)"))

    def build(self):
        from drape_fenicsx.materials import OrthotropicBending

        return OrthotropicBending(self.D1_Nmm, self.D2_Nmm, self.D12_Nmm, self.D66_Nmm)


def _tension(t: TensionSpec):
    from drape_fenicsx.materials import FibreTension

    return FibreTension(t.stiffness_N_per_mm, t.compression_factor, t.table.build() if t.table else None)


class WovenSpec(Strict):
    type: Literal["woven"]
    tension_warp: TensionSpec
    tension_weft: TensionSpec
    shear: ShearSpec
    viscosity_Ns_per_mm: float = Field(0.0, ge=0, **allowed(">= 0 N s/mm"))
    bending: BendingSpec | None = None

    def build(self, name: str):
        from drape_fenicsx.materials import WovenFabric

        return WovenFabric((_tension(self.tension_warp), _tension(self.tension_weft)), self.shear.build(),
                           viscosity=self.viscosity_Ns_per_mm,
                           bending=self.bending.build() if self.bending else None, name=name)


# ----------------------------------------------------------------------------- nonlinear bending
class SofteningMomentSpec(Strict):
    type: Literal["softening"]
    D0_Nmm: float = Field(gt=0, description="> 0 N mm (initial bending stiffness per unit width)")
    D_inf_Nmm: float = Field(gt=0, description="> 0 N mm and <= D0_Nmm (tangent stiffness beyond the knee)")
    kappa_c_per_mm: float = Field(gt=0, description="> 0 1/mm (knee curvature)")
    sharpness: float = Field(4.0, gt=0, description="> 0 (knee sharpness n)")

    @model_validator(mode="after")
    def _check(self):
        if self.D_inf_Nmm > self.D0_Nmm:
            raise ValueError("D_inf_Nmm must not exceed D0_Nmm")
        return self

    def build(self):
        from drape_fenicsx.bending_laws import SofteningMoment

        return SofteningMoment(self.D0_Nmm, self.D_inf_Nmm, self.kappa_c_per_mm, self.sharpness)


class TabulatedMomentSpec(Strict):
    type: Literal["table"]
    curvature_per_mm: list[float] = Field(min_length=2, description="from 0, strictly increasing (1/mm)")
    moment_Nmm_per_mm: list[float] = Field(min_length=2, description="from 0, strictly increasing (N mm/mm)")

    @model_validator(mode="after")
    def _check(self):
        self.build()  # (the law checks its table: from 0, strictly increasing)
        return self

    def build(self):
        from drape_fenicsx.bending_laws import TabulatedMoment

        return TabulatedMoment(tuple(self.curvature_per_mm), tuple(self.moment_Nmm_per_mm))


class LinearMomentSpec(Strict):
    type: Literal["linear"]
    D_Nmm: float = Field(gt=0, description="> 0 N mm")

    def build(self):
        from drape_fenicsx.bending_laws import LinearMoment

        return LinearMoment(self.D_Nmm)


MomentSpec = tagged("bending moment law", (SofteningMomentSpec, TabulatedMomentSpec, LinearMomentSpec))


class NonlinearBendingSpec(Strict):
    warp: MomentSpec
    weft: MomentSpec
    D12_Nmm: float = Field(0.0, ge=0, description=">= 0 N mm")
    D66_Nmm: float | None = Field(None, gt=0, description="> 0 N mm (twist)")

    def build(self):
        from drape_fenicsx.bending_laws import NonlinearBending

        return NonlinearBending(self.warp.build(), self.weft.build(), self.D12_Nmm, self.D66_Nmm)


class WovenNonlinearBendingSpec(WovenSpec):
    """``type = "woven"`` with a ``NonlinearBendingSpec`` bending table."""

    type: Literal["woven_nonlinear_bending"]
    bending: NonlinearBendingSpec | None = None


# ----------------------------------------------------------------------------- UD prepreg
class CrossCarreauSpec(Strict):
    eta0_Ns_per_mm: float = Field(gt=0, **allowed("> 0 N s/mm (zero-rate viscosity x thickness)"))
    time_constant_s: float = Field(1.0, ge=0, **allowed(">= 0 s"))
    n: float = Field(0.3, gt=0, le=1, **allowed("0 < n <= 1 (1: Newtonian)"))
    eta_inf_Ns_per_mm: float = Field(0.0, ge=0, **allowed(">= 0 N s/mm and <= eta0_Ns_per_mm"))
    law: Literal["cross", "carreau"] = Field("cross", **allowed("'cross' (eq. 6 of the direct-fibre-placement preform paper) or 'carreau'"))

    @model_validator(mode="after")
    def _check(self):
        if self.eta_inf_Ns_per_mm > self.eta0_Ns_per_mm:
            raise ValueError("eta_inf_Ns_per_mm must not exceed eta0_Ns_per_mm")
        return self

    def build(self):
        from drape_fenicsx.materials_ud import CrossCarreauViscosity

        return CrossCarreauViscosity(self.eta0_Ns_per_mm, self.time_constant_s, self.n,
                                     self.eta_inf_Ns_per_mm, self.law)


class ViscousBendingSpec(Strict):
    D1_Nmm: float = Field(gt=0, **allowed("> 0 N mm (bending stiffness per width along the fibres)"))
    D2_Nmm: float = Field(gt=0, **allowed("> 0 N mm (across the fibres)"))
    D12_Nmm: float = Field(0.0, ge=0, **allowed(">= 0 N mm"))
    D66_Nmm: float | None = Field(None, gt=0, **allowed("> 0 N mm (twist)"))
    viscosity_Nmm_s: float = Field(0.0, ge=0, **allowed(">= 0 N mm s (constant bending viscosity)"))

    def build(self):
        from drape_fenicsx.materials_ud import ViscousBending

        return ViscousBending(self.D1_Nmm, self.D2_Nmm, self.D12_Nmm, self.D66_Nmm, viscosity=self.viscosity_Nmm_s)


class UDSpec(Strict):
    type: Literal["ud"]
    fibre_tension: TensionSpec
    transverse_stiffness_N_per_mm: float = Field(gt=0, **allowed("> 0 N/mm (E2 x thickness, low)"))
    shear: ShearSpec
    shear_viscosity: CrossCarreauSpec | None = Field(None, **allowed("Cross/Carreau law of the shear rate"))
    viscosity_Ns_per_mm: float = Field(0.0, ge=0, **allowed(">= 0 N s/mm (Newtonian on the strain rate)"))
    bending: ViscousBendingSpec | None = None

    def build(self, name: str):
        from drape_fenicsx.materials_ud import UDPrepreg

        return UDPrepreg(_tension(self.fibre_tension), self.transverse_stiffness_N_per_mm, self.shear.build(),
                         self.shear_viscosity.build() if self.shear_viscosity else None,
                         viscosity=self.viscosity_Ns_per_mm,
                         bending=self.bending.build() if self.bending else None, name=name)


# ----------------------------------------------------------------------------- NCF
class AreaLockingSpec(Strict):
    stiffness_N_per_mm: float = Field(5.0, ge=0, **allowed(">= 0 N/mm (0 disables the locking)"))
    fibre_volume_fraction: float = Field(0.6, gt=0, lt=1, **allowed("0 < Vf0 < Vf_max"))
    max_fibre_volume_fraction: float = Field(0.907, gt=0, le=1, **allowed("Vf0 < Vf_max <= 1"))
    transition: float = Field(0.02, gt=0, le=1, **allowed("0 < width of the step in sqrt(det C) <= 1"))
    onset_area_ratio: float | None = Field(None, gt=0, le=1, **allowed(
        "0 < A/A0 <= 1 where the step starts (default A_min/A0 = Vf0/Vf_max)"))

    @model_validator(mode="after")
    def _check(self):
        if self.fibre_volume_fraction >= self.max_fibre_volume_fraction:
            raise ValueError("fibre_volume_fraction must be smaller than max_fibre_volume_fraction")
        return self

    def build(self):
        from drape_fenicsx.materials_ncf import AreaLocking

        return AreaLocking(self.stiffness_N_per_mm, self.fibre_volume_fraction, self.max_fibre_volume_fraction,
                           self.transition, self.onset_area_ratio)


def _locking(spec: AreaLockingSpec | None):
    return spec.build() if spec is not None and spec.stiffness_N_per_mm > 0 else None


class NCFUDSpec(Strict):
    type: Literal["ncf_ud"]
    roving_tension: TensionSpec
    shear: ShearSpec
    stitch_stiffness_N_per_mm: float = Field(0.5, ge=0, **allowed(">= 0 N/mm (K8, stitching across the rovings)"))
    slip_coupling: float = Field(100.0, ge=0, **allowed(">= 0 (beta: stitch softening by roving compression)"))
    compression_stiffness_N_per_mm: float = Field(0.5, ge=0, **allowed(">= 0 N/mm (K11, rovings pressed together)"))
    spacing_tension_stiffness_N_per_mm: float = Field(0.0, ge=0, **allowed(">= 0 N/mm (rovings pulled apart)"))
    area_locking: AreaLockingSpec | None = Field(None, **allowed("optional; default: no area locking"))
    bending: BendingSpec | None = None
    viscosity_Ns_per_mm: float = Field(0.0, ge=0, **allowed(">= 0 N s/mm"))

    def build(self, name: str):
        from drape_fenicsx.materials_ncf import UDNCF

        return UDNCF(_tension(self.roving_tension), self.shear.build(), self.stitch_stiffness_N_per_mm,
                     self.slip_coupling, self.compression_stiffness_N_per_mm,
                     self.spacing_tension_stiffness_N_per_mm, _locking(self.area_locking),
                     self.bending.build() if self.bending else None, self.viscosity_Ns_per_mm, name=name)


class NCFBDSpec(Strict):
    type: Literal["ncf_bd"]
    tension_1: TensionSpec
    tension_2: TensionSpec
    shear: ShearSpec
    shear_negative: ShearSpec | None = Field(None, **allowed("tau for negative shear (default: symmetric)"))
    stitch_stiffness_N_per_mm: float = Field(1.0, ge=0, **allowed(">= 0 N/mm (tension-only stitching)"))
    stitch_angle_deg: float = Field(0.0, ge=-180, le=180, **allowed(
        "-180..180 deg, stitch direction from roving 1 (e.g. -45 for +45/-45 stitched along 0 deg)"))
    area_locking: AreaLockingSpec = Field(AreaLockingSpec(), **allowed("on by default; stiffness 0 disables"))
    bending: BendingSpec | None = None
    viscosity_Ns_per_mm: float = Field(0.0, ge=0, **allowed(">= 0 N s/mm"))

    def build(self, name: str):
        from drape_fenicsx.materials_ncf import BDNCF

        return BDNCF((_tension(self.tension_1), _tension(self.tension_2)), self.shear.build(),
                     self.stitch_stiffness_N_per_mm, self.stitch_angle_deg,
                     self.shear_negative.build() if self.shear_negative else None,
                     _locking(self.area_locking), self.bending.build() if self.bending else None,
                     self.viscosity_Ns_per_mm, name=name)


# ----------------------------------------------------------------------------- rubber
_THICK = allowed("> 0 mm, reference sheet thickness (use the ply's thickness_mm)")


class NeoHookeanSpec(Strict):
    type: Literal["neo_hookean"]
    shear_modulus_MPa: float = Field(gt=0, **allowed("> 0 MPa"))
    thickness_mm: float = Field(gt=0, le=50, **_THICK)
    viscosity_Ns_per_mm: float = Field(0.0, ge=0, **allowed(">= 0 N s/mm (damping)"))

    def build(self, name: str):
        from drape_fenicsx.materials_rubber import NeoHookeanMembrane

        return NeoHookeanMembrane(self.shear_modulus_MPa, self.thickness_mm, self.viscosity_Ns_per_mm, name=name)


class MooneyRivlinSpec(Strict):
    type: Literal["mooney_rivlin"]
    C10_MPa: float = Field(ge=0, **allowed(">= 0 MPa"))
    C01_MPa: float = Field(**allowed("MPa, with C10 + C01 > 0"))
    thickness_mm: float = Field(gt=0, le=50, **_THICK)
    viscosity_Ns_per_mm: float = Field(0.0, ge=0, **allowed(">= 0 N s/mm (damping)"))

    @model_validator(mode="after")
    def _check(self):
        if self.C10_MPa + self.C01_MPa <= 0:
            raise ValueError("C10_MPa + C01_MPa must be > 0 (shear modulus 2 (C10 + C01))")
        return self

    def build(self, name: str):
        from drape_fenicsx.materials_rubber import MooneyRivlinMembrane

        return MooneyRivlinMembrane(self.C10_MPa, self.C01_MPa, self.thickness_mm, self.viscosity_Ns_per_mm,
                                    name=name)


class OgdenSpec(Strict):
    type: Literal["ogden"]
    preset: Literal["meunier_silicone", "meunier_silicone_x20"] | None = Field(None, **allowed(
        "'meunier_silicone' (the silicone of Table 1 of the rubber-membrane preforming report) or 'meunier_silicone_x20' (mu x 20), or give mu_MPa and alpha"))
    mu_MPa: list[float] | None = Field(None, min_length=1, max_length=6, **allowed("1..6 values, MPa"))
    alpha: list[float] | None = Field(None, min_length=1, max_length=6, **allowed("as many non-zero values as mu_MPa"))
    thickness_mm: float = Field(gt=0, le=50, **_THICK)
    viscosity_Ns_per_mm: float = Field(0.0, ge=0, **allowed(">= 0 N s/mm (damping)"))

    @model_validator(mode="after")
    def _check(self):
        given = self.mu_MPa is not None or self.alpha is not None
        if (self.preset is not None) == given:
            raise ValueError("give either preset or both mu_MPa and alpha")
        if given:
            if self.mu_MPa is None or self.alpha is None or len(self.mu_MPa) != len(self.alpha):
                raise ValueError("mu_MPa and alpha must have the same length")
            if any(a == 0 for a in self.alpha):
                raise ValueError("alpha values must be non-zero")
            if sum(m * a for m, a in zip(self.mu_MPa, self.alpha)) <= 0:
                raise ValueError("the initial shear modulus 1/2 sum mu_p alpha_p must be > 0")
        return self

    def build(self, name: str):
        from drape_fenicsx.materials_rubber import OgdenMembrane, ogden_preset

        if self.preset is not None:
            mat = ogden_preset(self.preset, self.thickness_mm, self.viscosity_Ns_per_mm)
            return OgdenMembrane(mat.terms, mat.thickness, mat.viscosity, name=name)
        return OgdenMembrane(tuple(zip(self.mu_MPa, self.alpha)), self.thickness_mm, self.viscosity_Ns_per_mm,
                             name=name)


_KINDS = (WovenSpec, WovenNonlinearBendingSpec, UDSpec, NCFUDSpec, NCFBDSpec, NeoHookeanSpec, MooneyRivlinSpec,
          OgdenSpec)
MaterialSpec = tagged("material type", _KINDS)
MATERIAL_SPECS = dict(zip(tags_of(MaterialSpec), _KINDS))  # type name -> spec (a material card's check)
