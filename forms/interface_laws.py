"""Interface laws for tool-ply and ply-ply contact, from the forming literature (installed as
``drape_fenicsx.forms.interface_laws``).

Every law is a separate, interchangeable object for ``Tool(..., interface=law)``; the
model (``drape_fenicsx/model.py::FormingModel._tool_terms``) calls

* ``law.critical_stress(p, slip_rate=, temperature=, gap=, dt=, slip=, normal_traction=)``:
  the sliding shear stress tau (UFL, MPa). ``p`` is the compressive part of the normal
  traction (MPa), ``slip_rate`` = |s|_eps/dt (mm/s) with s the incremental tangential slip
  (mm) and dt the physical increment (s), ``temperature`` the ply temperature (deg C,
  Constant or P1 Function), ``gap`` the effective gap g_eff = g - t/2 (mm, < 0 in
  penetration);
* optionally ``law.normal_pressure(g_eff, k_n, gap_rate=)``: the normal traction (MPa,
  > 0 pushes the ply off the tool, < 0 = adhesion/tension), k_n the model's penalty
  (N/mm^3), gap_rate = (g_eff - g_eff_prev)/dt (mm/s).

The model applies the friction traction t = -tau s/sqrt(|s|^2 + eps^2). Each law also
gives its closed form with numpy (``analytic_stress(p, v, T)``: tau of steady sliding
at pressure p, slip rate v, temperature T), used by the virtual friction rig
(``drape_fenicsx/friction_rig.py``) and the tests, and ``fitted_rate_range`` (mm/s, or
None when the source gives none), reported against the rates of a run by
``drape_fenicsx/rates.py``.

Parameters marked "table" may be a number or a ``Table1D`` over temperature (deg C):
they are evaluated locally, pointwise from the ply temperature field. Tables are held
at their end values outside their range (never extrapolated: an extrapolated friction
could turn negative).

Laws (sources: the fibre-placement, thermoforming and wet-moulding papers; titles in DEVELOPING.md):

1. ``TableCoulomb`` - tool-ply Coulomb with mu(T, v) (the fibre-placement paper sec. 3.1, eq. 1, Fig. 2).
2. ``PenaltyCoulomb``, ``PenaltyPolymer`` and their combination ``PenaltyCoulombPolymer``
   - ply-ply binder friction (the fibre-placement paper eqs. 3-6, pressure split as in sec. 4).
3. ``HerseyLubricated`` - lubricated (Hersey number) friction (the thermoforming paper eqs. 10-11).
4. ``CrossCoulombAdhesion`` - normal law with adhesion and damping, penalty-regularised
   stick/slip with critical stress mu p + viscous Cross term (the wet-moulding paper eqs. 1-3, Table 1).
5. ``OrientationDependent`` - critical stress scaled by a function of the relative fibre
   angle across the interface (30 % less at +-45, the wet-moulding paper).
6. ``Tack`` - adhesion/tack: tension up to a strength, then debonding (the fibre-placement paper sec. 4
   mentions a binder adhesion model; the wet-moulding paper eq. 1 is the other adhesive normal law).

Numbers that the papers give only in figures are not in the text: those presets are
named ``*_placeholder`` and documented as such.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np
import ufl

from drape_fenicsx.tables import Table1D

_TINY = 1e-30  # keeps powers and square roots differentiable at exactly zero


# ----------------------------------------------------------------------------- helpers
def param_ufl(value, temperature):
    """A parameter as UFL: a number, or a Table1D over temperature (held at its ends)."""
    if isinstance(value, Table1D):
        T = ufl.min_value(ufl.max_value(temperature, value.x[0]), value.x[-1])
        return value.ufl(T)
    return float(value)


def param_np(value, temperature):
    """The same parameter with numpy."""
    if isinstance(value, Table1D):
        return value(np.clip(temperature, value.x[0], value.x[-1]))
    return float(value) + 0.0 * np.asarray(temperature, dtype=float)


def _is_table(value) -> bool:
    return isinstance(value, Table1D)


def _in_contact(gap, contact_range=0.0):
    """UFL indicator of the interface being in contact (g_eff < range)."""
    return ufl.lt(gap, contact_range)


def _lerp_ufl(xs, ys, s):
    """Piecewise-linear interpolation of UFL values ys at nodes xs, s clamped to [x0, xn]."""
    if len(xs) == 1:
        return ys[0]
    s = ufl.min_value(ufl.max_value(s, xs[0]), xs[-1])
    expr = None
    for k in reversed(range(len(xs) - 1)):
        w = (s - xs[k]) / (xs[k + 1] - xs[k])
        seg = ys[k] + w * (ys[k + 1] - ys[k])
        expr = seg if expr is None else ufl.conditional(ufl.lt(s, xs[k + 1]), seg, expr)
    return expr


class InterfaceLaw:
    """Common interface of the laws (see the module docstring).

    Class attributes: ``name`` (registry key), ``source`` (paper and equations),
    ``PRESETS`` (named parameter sets). Instance attributes: ``fitted_rate_range`` (mm/s)
    and ``fitted_pressure_range`` (MPa): the ranges the parameters were fitted on, or None;
    ``contact_range_mm``: the gap below which the interface counts as in contact (0 for
    penalty contact, > 0 for adhesive laws).
    """

    name = "law"
    source = ""
    PRESETS: dict = {}
    fitted_rate_range = None
    fitted_pressure_range = None
    contact_range_mm = 0.0

    def is_active(self) -> bool:
        return True

    @classmethod
    def preset(cls, name: str, **overrides):
        """The named parameter set of the source, with optional overrides."""
        key = _preset_key(name)
        table = {_preset_key(k): v for k, v in cls.PRESETS.items()}
        if key not in table:
            raise KeyError(f"{cls.__name__}: unknown preset {name!r}; presets: {', '.join(cls.PRESETS)}")
        params = dict(table[key])
        params.update(overrides)
        return cls(**params)

    @classmethod
    def preset_names(cls) -> list[str]:
        return list(cls.PRESETS)

    def describe(self) -> dict:
        out = {"law": self.name, "source": self.source}
        if hasattr(self, "__dataclass_fields__"):
            for f in fields(self):
                v = getattr(self, f.name)
                out[f.name] = v.describe() if isinstance(v, InterfaceLaw) else (
                    {"table_x": v.x, "table_y": v.y} if _is_table(v) else v)
        return out


def _preset_key(name: str) -> str:
    return name.replace(" ", "").replace("_", "").replace("-", "").lower()


# ----------------------------------------------------------------------------- 1. tool-ply Coulomb mu(T, v)
@dataclass(frozen=True)
class TableCoulomb(InterfaceLaw):
    """Coulomb friction with a tabulated coefficient mu(T, v) (the fibre-placement paper sec. 3.1).

    tau = scale * mu(T, v) * p.

    The bench of the fibre-placement paper pulls one tow between two heated guides loaded by weights and
    evaluates eq. (1) mu(T, v) = F_pull / (2 F_normal) (friction on both faces). Fig. 2(b)
    shows mu nearly independent of v and p at 160 C and higher, rate-dependent values at
    lower temperature; its numbers are not in the text. mu is interpolated bilinearly in
    (T, log10 v) - rate effects in friction are close to logarithmic - and held at the
    table's edges outside it. ``scale`` applies calibrations of the fibre-placement paper: x 0.8 after the
    double-dome comparison (sec. 5.2), or x 0.5 when the blank-holder force is doubled
    for the split ply-ply model (sec. 4).

    Args:
        temperatures_C: table temperatures (deg C, increasing).
        speeds_mm_s: table slip rates (mm/s, increasing, > 0).
        mu: rows of coefficients, one row per temperature, one column per speed.
        scale: calibration factor (-).
    """

    temperatures_C: tuple = (120.0, 140.0, 160.0)
    speeds_mm_s: tuple = (0.5, 2.0, 8.0, 32.0)
    mu: tuple = ((0.34, 0.38, 0.42, 0.46), (0.27, 0.29, 0.31, 0.33), (0.20, 0.20, 0.21, 0.21))
    scale: float = 1.0

    name = "coulomb_table"
    source = "the fibre-placement paper sec. 3.1, eq. (1), Fig. 2(b)"
    # Fig. 2(b) numbers are not in the paper's text: this table is a documented placeholder
    # with the reported trends (flat at 160 C; higher and rate-dependent at 120-140 C).
    PRESETS = {"fibre_placement_placeholder": {},
               "fibre_placement_placeholder_calibrated": {"scale": 0.8}}

    def __post_init__(self):
        T, v = np.asarray(self.temperatures_C, float), np.asarray(self.speeds_mm_s, float)
        mu = np.asarray(self.mu, float)
        if mu.shape != (T.size, v.size):
            raise ValueError(f"mu must have {T.size} rows x {v.size} columns, got {mu.shape}")
        if np.any(np.diff(T) <= 0) or np.any(np.diff(v) <= 0) or v[0] <= 0:
            raise ValueError("temperatures_C and speeds_mm_s must increase; speeds must be > 0")
        if np.any(mu < 0) or self.scale < 0:
            raise ValueError("friction coefficients must be >= 0")

    @property
    def fitted_rate_range(self):
        return (float(self.speeds_mm_s[0]), float(self.speeds_mm_s[-1]))

    @property
    def fitted_temperature_range(self):
        return (float(self.temperatures_C[0]), float(self.temperatures_C[-1]))

    def is_active(self) -> bool:
        return self.scale > 0 and float(np.max(self.mu)) > 0

    def mu_ufl(self, slip_rate, temperature):
        lv = [math.log10(v) for v in self.speeds_mm_s]
        v = ufl.min_value(ufl.max_value(slip_rate, self.speeds_mm_s[0]), self.speeds_mm_s[-1])
        s = ufl.ln(v) / math.log(10.0)
        rows = [_lerp_ufl(lv, [float(m) for m in row], s) for row in self.mu]
        return self.scale * _lerp_ufl([float(t) for t in self.temperatures_C], rows, temperature)

    def mu_np(self, slip_rate, temperature):
        """mu(T, v) with numpy (scalars or arrays of equal shape)."""
        lv = np.log10(self.speeds_mm_s)
        table = np.asarray(self.mu, float)

        def one(v, T):
            s = math.log10(min(max(v, self.speeds_mm_s[0]), self.speeds_mm_s[-1]))
            rows = [np.interp(s, lv, row) for row in table]
            return np.interp(T, self.temperatures_C, rows)  # np.interp holds the end values

        return self.scale * np.vectorize(one, otypes=[float])(slip_rate, temperature)

    def critical_stress(self, pressure, slip_rate=None, temperature=None, **kw):
        return self.mu_ufl(slip_rate, temperature) * pressure

    def analytic_stress(self, pressure, slip_rate, temperature=20.0):
        return self.mu_np(slip_rate, temperature) * np.asarray(pressure, float)


# ----------------------------------------------------------------------------- 2. ply-ply binder friction
@dataclass(frozen=True)
class PenaltyCoulomb(InterfaceLaw):
    """Penalty contact with Coulomb friction, the fibre-placement paper eq. (3): tau = mu E_p delta = mu p.

    E_p delta is the penalty contact pressure p (the model's normal law). mu: number or
    table over temperature.
    """

    mu: object = 0.2

    name = "penalty_coulomb"
    source = "the fibre-placement paper eq. (3)"
    PRESETS = {"fibre_placement_placeholder": {"mu": 0.2}}

    def is_active(self) -> bool:
        return _is_table(self.mu) or float(self.mu) > 0

    def critical_stress(self, pressure, slip_rate=None, temperature=None, **kw):
        return param_ufl(self.mu, temperature) * pressure

    def analytic_stress(self, pressure, slip_rate, temperature=20.0):
        return param_np(self.mu, temperature) * pressure


@dataclass(frozen=True)
class PenaltyPolymer(InterfaceLaw):
    """Penalty contact with polymer (hydrodynamic) friction, the fibre-placement paper eqs. (4)-(6).

        tau = tau_p + tau_0 + a (p + p_0)^b * gamma_dot * eta_c        (4)
        gamma_dot = v / h                                             (5)
        eta_c = eta_0 / (1 + (C gamma_dot)^(1 - n))                    (6)

    v: slip rate (mm/s); h: binder film thickness (mm); eta_0: zero-rate viscosity (MPa s);
    C: time constant (s); n: power-law index (-); tau_0 (MPa); a (MPa^-b) and b (-): the
    pressure dependence; p_0 (MPa) keeps the pressure term finite and differentiable at p = 0.
    tau_p, "the contribution to the penalty contact", is the tangential penalty (stick)
    stress. Here the stick is the slip regularisation of the model, t = -tau s/|s|_eps, so
    tau_p is not added again: in steady sliding it vanishes.

    The equivalent shear rate gamma_dot_q of eq. (6) is the film shear rate v/h of eq. (5).
    The stress acts only in contact (g_eff < 0): tau_0 and the p_0 term would otherwise
    drag on nodes that do not touch. tau_0, a, eta_0 may be tables over temperature.
    The fibre-placement paper fits this law to Fig. 3 without listing the values: the preset is a
    placeholder of the right order (binder melt ~50 Pa s, film 20 um, kPa stresses).
    """

    tau0: object = 2e-4
    a: object = 4.0
    p0: float = 0.01
    b: float = 0.5
    h: float = 0.02
    eta0: object = 5e-5
    C: float = 0.05
    n: float = 0.4

    name = "penalty_polymer"
    source = "the fibre-placement paper eqs. (4)-(6)"
    PRESETS = {"fibre_placement_placeholder": {}}

    def __post_init__(self):
        if self.h <= 0:
            raise ValueError("film thickness h must be > 0 mm")
        if self.b < 1 and self.p0 <= 0:
            raise ValueError("p0 must be > 0 MPa when b < 1 ((p + p0)^b must stay differentiable at p = 0)")
        if self.C < 0:
            raise ValueError("C must be >= 0 s")

    def viscous_stress_ufl(self, pressure, slip_rate, temperature):
        gdot = slip_rate / self.h
        eta_c = param_ufl(self.eta0, temperature) / (1.0 + (self.C * gdot + _TINY) ** (1.0 - self.n))
        return param_ufl(self.a, temperature) * (pressure + self.p0) ** self.b * gdot * eta_c

    def critical_stress(self, pressure, slip_rate=None, temperature=None, gap=None, **kw):
        tau = param_ufl(self.tau0, temperature) + self.viscous_stress_ufl(pressure, slip_rate, temperature)
        return ufl.conditional(_in_contact(gap), tau, 0.0) if gap is not None else tau

    def viscous_stress_np(self, pressure, slip_rate, temperature):
        gdot = np.asarray(slip_rate, float) / self.h
        eta_c = param_np(self.eta0, temperature) / (1.0 + (self.C * gdot) ** (1.0 - self.n))
        return param_np(self.a, temperature) * (np.asarray(pressure, float) + self.p0) ** self.b * gdot * eta_c

    def analytic_stress(self, pressure, slip_rate, temperature=20.0):
        return param_np(self.tau0, temperature) + self.viscous_stress_np(pressure, slip_rate, temperature)


@dataclass(frozen=True)
class PenaltyCoulombPolymer(InterfaceLaw):
    """Ply-ply binder interface of the fibre-placement paper sec. 4: penalty-Coulomb + penalty-polymer.

        tau = tau_coulomb(w_c p) + tau_polymer(w_p p)

    "The interface model consists of two penalty contacts and therefore, the applied
    normal pressure is split equally between both friction models": the default shares
    are w_c = w_p = 1/2. The fibre-placement paper then doubled the blank-holder force (and halved the
    tool-ply mu) so that each sub-model saw the measured pressure; parameters fitted that
    way belong with shares (1, 1) here, where a single contact carries the real pressure.
    """

    coulomb: PenaltyCoulomb = PenaltyCoulomb()
    polymer: PenaltyPolymer = PenaltyPolymer()
    shares: tuple = (0.5, 0.5)

    name = "ply_ply_binder"
    source = "the fibre-placement paper eqs. (3)-(6), sec. 4 (pressure split)"
    PRESETS = {"fibre_placement_placeholder": {},
               "fibre_placement_placeholder_full_pressure": {"shares": (1.0, 1.0)}}

    def __post_init__(self):
        if len(self.shares) != 2 or min(self.shares) < 0:
            raise ValueError("shares must be two numbers >= 0")

    def critical_stress(self, pressure, slip_rate=None, temperature=None, gap=None, **kw):
        wc, wp = self.shares
        return (self.coulomb.critical_stress(wc * pressure, slip_rate=slip_rate, temperature=temperature, gap=gap)
                + self.polymer.critical_stress(wp * pressure, slip_rate=slip_rate, temperature=temperature, gap=gap))

    def analytic_stress(self, pressure, slip_rate, temperature=20.0):
        wc, wp = self.shares
        return (self.coulomb.analytic_stress(wc * np.asarray(pressure, float), slip_rate, temperature)
                + self.polymer.analytic_stress(wp * np.asarray(pressure, float), slip_rate, temperature))


# ----------------------------------------------------------------------------- 3. Hersey lubricated friction
@dataclass(frozen=True)
class HerseyLubricated(InterfaceLaw):
    """Lubricated (hydrodynamic) friction with the Hersey number, the thermoforming paper eqs. (10)-(11).

    The thermoforming paper (force form, per slave node / pull-out specimen):

        mu_eff = C1 H_e + C2,   H_e = eta V / F_N                       (10)
        F_T = -(C1 eta |V| + C2 F_N) V/|V|                             (11)

    H_e has units 1/mm^2 (MPa s * mm/s / N), so C1 is an area (mm^2). Per unit area, on the
    pull-out specimen of contact area A_test on which C1 and C2 were fitted, F = tau A_test
    and F_N = p A_test give the stress form used here:

        tau = (C1 / A_test) eta(T) |V| + C2 p

    which reproduces eqs. (10)-(11) exactly on the test specimen and does not depend on
    the mesh (a nodal form with the tributary area of each node would). C1/A_test (1/mm)
    is the inverse of an effective film thickness. The resin viscosity is linear in
    temperature over the process range (the thermoforming paper):

        eta(T) = max(eta_ref + deta_dT (T - T_ref), eta_min)

    The viscous term acts only in contact (g_eff < 0). The thermoforming paper gives no values: the
    preset is a placeholder for carbon/PEEK at 320-375 C (eta ~ 350-700 Pa s).
    """

    C1_mm2: float = 1250.0
    C2: float = 0.1
    test_area_mm2: float = 2500.0
    eta_ref_MPa_s: float = 5.0e-4
    deta_dT_MPa_s_per_C: float = -6.0e-6
    T_ref_C: float = 350.0
    eta_min_MPa_s: float = 1.0e-6

    name = "hersey"
    source = "the thermoforming paper eqs. (10)-(11)"
    PRESETS = {"thermoforming_peek_placeholder": {}}

    def __post_init__(self):
        if self.C1_mm2 < 0 or self.C2 < 0 or self.test_area_mm2 <= 0 or self.eta_min_MPa_s <= 0:
            raise ValueError("C1 >= 0 mm^2, C2 >= 0, test area > 0 mm^2, eta_min > 0 MPa s")

    def eta_ufl(self, temperature):
        return ufl.max_value(self.eta_ref_MPa_s + self.deta_dT_MPa_s_per_C * (temperature - self.T_ref_C),
                             self.eta_min_MPa_s)

    def eta_np(self, temperature):
        return np.maximum(self.eta_ref_MPa_s + self.deta_dT_MPa_s_per_C * (np.asarray(temperature, float)
                                                                             - self.T_ref_C), self.eta_min_MPa_s)

    def critical_stress(self, pressure, slip_rate=None, temperature=None, gap=None, **kw):
        visc = self.C1_mm2 / self.test_area_mm2 * self.eta_ufl(temperature) * slip_rate
        if gap is not None:
            visc = ufl.conditional(_in_contact(gap), visc, 0.0)
        return visc + self.C2 * pressure

    def analytic_stress(self, pressure, slip_rate, temperature=20.0):
        return (self.C1_mm2 / self.test_area_mm2 * self.eta_np(temperature) * np.asarray(slip_rate, float)
                + self.C2 * np.asarray(pressure, float))

    def mu_eff(self, normal_force_N, speed_mm_s, temperature=20.0):
        """The thermoforming paper eq. (10) on the test specimen: mu_eff = C1 eta V / F_N + C2."""
        return self.C1_mm2 * self.eta_np(temperature) * speed_mm_s / normal_force_N + self.C2


# ----------------------------------------------------------------------------- 4. the wet-moulding paper contact model
# the wet-moulding paper test: sled of 718 g or 1218 g on 3600 mm^2; 100, 350, 700 mm/min
_G = 9.81e-3  # weight of one gram under standard gravity, N
_WET_MOULDING_TEST_PRESSURES = (718 * _G / 3600.0, 1218 * _G / 3600.0)
_WET_MOULDING_TEST_RATES = (100.0 / 60.0, 700.0 / 60.0)


@dataclass(frozen=True)
class CrossCoulombAdhesion(InterfaceLaw):
    """The wet-moulding paper contact model (after Doerr et al.): adhesive normal law, penalty-regularised
    stick/slip, critical stress Coulomb + Cross viscosity.

    Normal traction, eq. (1), with xi_3 = g_eff and N > 0 in tension (the paper's convention);
    the traction passed to the model is p = -N:

        N = 0                          xi_3 >= xi_3max      (no contact)
        N = c_n^T xi_3 + d_n xi_3_dot   0 <= xi_3 < xi_3max   (adhesion)
        N = c_n^P xi_3 + d_n xi_3_dot   xi_3 < 0              (penetration)

    Tangential traction, eq. (2): sticking T = c_T xi_T + d_T xi_T_dot for Phi <= 0,
    sliding T = tau_crit xi_T_dot/|xi_T_dot|. On the incremental slip s of the model
    (xi_T_dot = s/dt) the stick branch is -(c_T + d_T/dt) s = -k_T s, and the smooth
    return map used here is

        t = -tau_crit s / sqrt(|s|^2 + (tau_crit/k_T)^2)

    (stick stiffness k_T for |s| << tau_crit/k_T, exact sliding for |s| >> tau_crit/k_T).
    ``critical_stress`` returns tau_crit |s|_eps / sqrt(|s|^2 + (tau_crit/k_T)^2) so that the
    model's -tau s/|s|_eps is this traction (|s|_eps = slip_rate dt). With c_T = None the
    model's own eps-regularisation is the stick law. The tangential elastic displacement
    is not carried over increments (the model's slip is incremental), so a sustained
    stick load creeps at the rate k_T-regularisation allows.

    Critical stress, eq. (3):

        tau_crit = 0                        xi_3 >= xi_3max
        tau_crit = eta(|xi_T_dot|)          0 <= xi_3 < xi_3max
        tau_crit = mu p + eta(|xi_T_dot|)   xi_3 < 0
        eta(r) = (eta_0 - eta_inf) / (1 + m r^(1-n)) + eta_inf

    Units (Table 1 lists eta_0, eta_inf and m in "MPas/mm"): read as MPa s/mm, eta is a
    viscous coefficient per unit slip rate, so the stress term is eta(r) * r (MPa) with
    r = |xi_T_dot| in mm/s; m then carries (s/mm)^(1-n) so that m r^(1-n) is a number
    (its "MPas/mm" label in Table 1 cannot be literal). With this reading the dry set
    (eta = 1e-7 MPa s/mm) adds only 1e-6 MPa at 10 mm/s to mu p ~ 6e-4 MPa - "dry" - and
    the infiltrated sets mainly lower mu, with a small rate effect, as the wet-moulding paper reports.
    ``viscous_term="stress"`` reads eq. (3) literally instead (eta in MPa, added as is).

    As in eq. (1), N jumps from c_n^T xi_3max to 0 at xi_3max and the law has no history:
    keep c_n^T xi_3max small (it is the peel strength) and start blanks touching (xi_3 = 0)
    or beyond xi_3max.

    Table 1 gives mu, eta_0, eta_inf, m, n; the wet-moulding paper uses constant normal parameters
    without listing them: c_n^P defaults to the model penalty k_n, c_n^T, xi_3max and d_n
    are placeholders (max. adhesion stress c_n^T xi_3max = 1e-3 MPa, half the sled pressure).
    The presets were fitted for slip rates 100-700 mm/min and sled pressures 1.96-3.32 kPa.
    mu, eta_0, eta_inf may be tables over temperature.
    """

    mu: object = 0.29
    eta0: object = 1e-7
    eta_inf: object = 1e-7
    m: float = 1.0
    n: float = 1.0
    c_n_penetration: float | None = None  # N/mm^3; None: the model penalty k_n
    c_n_tension: float = 0.02  # N/mm^3 (placeholder)
    xi3_max: float = 0.05  # mm (placeholder)
    d_n: float = 0.0  # N s/mm^3
    c_T: float | None = None  # N/mm^3; None: the model's eps regularisation
    d_T: float = 0.0  # N s/mm^3
    viscous_term: str = "rate"  # "rate": eta(r) r ; "stress": eta(r) (literal eq. 3)
    fitted_rate_range: tuple | None = _WET_MOULDING_TEST_RATES
    fitted_pressure_range: tuple | None = _WET_MOULDING_TEST_PRESSURES

    name = "cross_coulomb"
    source = "the wet-moulding paper eqs. (1)-(3), Table 1"
    PRESETS = {
        "dry": {"mu": 0.290, "eta0": 1e-7, "eta_inf": 1e-7, "m": 1.0, "n": 1.0},
        "20 mPas": {"mu": 0.223, "eta0": 1e-4, "eta_inf": 2e-6, "m": 0.01, "n": -5.0},
        "135 mPas": {"mu": 0.203, "eta0": 9e-5, "eta_inf": 3e-6, "m": 0.01, "n": -5.0},
        "250 mPas": {"mu": 0.185, "eta0": 7e-5, "eta_inf": 5e-6, "m": 0.01, "n": -5.0},
    }

    def __post_init__(self):
        if self.viscous_term not in ("rate", "stress"):
            raise ValueError("viscous_term must be 'rate' or 'stress'")
        if self.xi3_max < 0 or self.c_n_tension < 0 or self.d_n < 0 or self.d_T < 0:
            raise ValueError("xi3_max, c_n_tension, d_n, d_T must be >= 0")
        if self.c_T is not None and self.c_T <= 0:
            raise ValueError("c_T must be > 0 N/mm^3 (or None)")

    @property
    def contact_range_mm(self):
        return self.xi3_max

    # -- normal
    def normal_pressure(self, gap_eff, k_n, gap_rate=None):
        cP = k_n if self.c_n_penetration is None else self.c_n_penetration
        damp = self.d_n * gap_rate if (gap_rate is not None and self.d_n > 0) else 0.0
        N_pen = cP * gap_eff + damp
        N_adh = self.c_n_tension * gap_eff + damp
        N = ufl.conditional(ufl.lt(gap_eff, 0.0), N_pen,
                            ufl.conditional(ufl.lt(gap_eff, self.xi3_max), N_adh, 0.0))
        return -N

    def normal_traction_np(self, gap, gap_rate=0.0, k_n=None):
        """The wet-moulding paper eq. (1) as p = -N (MPa) with numpy."""
        g = np.asarray(gap, float)
        cP = k_n if self.c_n_penetration is None else self.c_n_penetration
        damp = self.d_n * np.asarray(gap_rate, float)
        N = np.where(g < 0, cP * g + damp, np.where(g < self.xi3_max, self.c_n_tension * g + damp, 0.0))
        return -N

    # -- tangential
    def eta_ufl(self, rate, temperature):
        e0, ei = param_ufl(self.eta0, temperature), param_ufl(self.eta_inf, temperature)
        return (e0 - ei) / (1.0 + self.m * (rate + _TINY) ** (1.0 - self.n)) + ei

    def eta_np(self, rate, temperature):
        e0, ei = param_np(self.eta0, temperature), param_np(self.eta_inf, temperature)
        return (e0 - ei) / (1.0 + self.m * np.asarray(rate, float) ** (1.0 - self.n)) + ei

    def _viscous_ufl(self, rate, temperature):
        eta = self.eta_ufl(rate, temperature)
        return eta * rate if self.viscous_term == "rate" else eta

    def _viscous_np(self, rate, temperature):
        eta = self.eta_np(rate, temperature)
        return eta * np.asarray(rate, float) if self.viscous_term == "rate" else eta

    def tau_crit_ufl(self, pressure, slip_rate, temperature, gap):
        visc = self._viscous_ufl(slip_rate, temperature)
        coul = param_ufl(self.mu, temperature) * pressure
        if gap is None:
            return coul + visc
        return ufl.conditional(ufl.lt(gap, 0.0), coul + visc,
                               ufl.conditional(ufl.lt(gap, self.xi3_max), visc, 0.0))

    def critical_stress(self, pressure, slip_rate=None, temperature=None, gap=None, dt=None, slip=None, **kw):
        tau = self.tau_crit_ufl(pressure, slip_rate, temperature, gap)
        if self.c_T is None or slip is None or dt is None:
            return tau
        k_T = self.c_T + self.d_T / dt
        s_eps = slip_rate * dt  # = sqrt(|s|^2 + eps^2)
        return tau * s_eps / ufl.sqrt(ufl.dot(slip, slip) + (tau / k_T) ** 2 + _TINY)

    def analytic_stress(self, pressure, slip_rate, temperature=20.0, gap=-1.0):
        """tau_crit of steady sliding (eq. 3) at pressure p, rate v; gap selects the regime."""
        visc = self._viscous_np(slip_rate, temperature)
        coul = param_np(self.mu, temperature) * np.asarray(pressure, float)
        g = np.asarray(gap, float)
        return np.where(g < 0, coul + visc, np.where(g < self.xi3_max, visc, 0.0))


# ----------------------------------------------------------------------------- 5. orientation dependence
class _OnBaseLaw(InterfaceLaw):
    """A law that modifies a ``base`` law: where it was fitted and whether it acts come from the base."""

    @property
    def fitted_rate_range(self):
        return self.base.fitted_rate_range

    @property
    def fitted_pressure_range(self):
        return self.base.fitted_pressure_range

    def is_active(self) -> bool:
        return self.base.is_active()


@dataclass(frozen=True)
class OrientationDependent(_OnBaseLaw):
    """A law whose critical stress depends on the relative fibre angle across the interface.

        tau = f(dtheta) * tau_base

    Default f (the wet-moulding paper: "the critical tangential stress is reduced by 30 % to account for
    the relative contact orientation of +-45"): f = 1 - reduction * sin^2(2 dtheta), i.e.
    f(0) = f(90) = 1 and f(45) = 1 - reduction, smooth in between and 90-degree periodic as
    a biaxial (0/90) fabric is. ``factor_table`` (dtheta in deg over [0, period/2] -> f)
    replaces it, e.g. a UD interface with ``period_deg=180``; the fibre-placement paper (UD tows with binder)
    found no influence within 45-90 deg.

    The angle is either a constant ``relative_angle_deg`` (reference configuration) or,
    with ``ply_fibre`` (a UFL 3-vector, e.g. ``ply.kin.fibre_direction[0]``, the current
    fibre of the ply) and ``other_fibre`` (a 3-vector of the other surface: tool or rigid
    outer ply), evaluated from the current directions: cos dtheta = |a.b|/(|a||b|).
    """

    base: InterfaceLaw = None
    relative_angle_deg: float | None = 45.0
    reduction: float = 0.3
    factor_table: Table1D | None = None
    period_deg: float = 90.0
    ply_fibre: object = None
    other_fibre: tuple | None = None

    name = "orientation"
    source = "the wet-moulding paper (30 % reduction at +-45), the fibre-placement paper sec. 3.2"

    def __post_init__(self):
        if self.base is None:
            raise ValueError("OrientationDependent needs a base law")
        if not 0 <= self.reduction < 1:
            raise ValueError("reduction must be in [0, 1)")
        if self.period_deg not in (90.0, 180.0):
            raise ValueError("period_deg must be 90 (biaxial) or 180 (UD)")
        if (self.ply_fibre is None) != (self.other_fibre is None):
            raise ValueError("give both ply_fibre and other_fibre, or neither")
        if self.ply_fibre is None and self.relative_angle_deg is None:
            raise ValueError("give relative_angle_deg or ply_fibre/other_fibre")
        if hasattr(self.base, "normal_pressure"):
            object.__setattr__(self, "normal_pressure", self.base.normal_pressure)

    @property
    def contact_range_mm(self):
        return self.base.contact_range_mm

    def factor_np(self, dtheta_deg):
        d = np.abs(np.asarray(dtheta_deg, float)) % self.period_deg
        d = np.minimum(d, self.period_deg - d)
        if self.factor_table is not None:
            return self.factor_table(np.clip(d, self.factor_table.x[0], self.factor_table.x[-1]))
        return 1.0 - self.reduction * np.sin(2.0 * np.radians(d)) ** 2

    def factor_ufl(self):
        if self.ply_fibre is None:
            return float(self.factor_np(self.relative_angle_deg))
        a = self.ply_fibre
        b = ufl.as_vector([float(c) for c in self.other_fibre])
        c = abs(ufl.dot(a, b)) / ufl.sqrt(ufl.dot(a, a) * ufl.dot(b, b))  # |cos dtheta|, dtheta in [0, 90]
        c = ufl.min_value(c, 1.0)
        if self.factor_table is None:
            return 1.0 - self.reduction * 4.0 * c**2 * (1.0 - c**2)  # sin^2(2 dtheta)
        d = ufl.acos(c) * 180.0 / math.pi
        if self.period_deg == 90.0:
            d = ufl.min_value(d, 90.0 - d)
        t = self.factor_table
        return t.ufl(ufl.min_value(ufl.max_value(d, t.x[0]), t.x[-1]))

    def critical_stress(self, pressure, **kw):
        return self.factor_ufl() * self.base.critical_stress(pressure, **kw)

    def analytic_stress(self, pressure, slip_rate, temperature=20.0, **kw):
        if self.relative_angle_deg is None:
            raise ValueError("analytic_stress needs a constant relative_angle_deg")
        return self.factor_np(self.relative_angle_deg) * self.base.analytic_stress(pressure, slip_rate,
                                                                                    temperature, **kw)


# ----------------------------------------------------------------------------- 6. adhesion / tack
@dataclass(frozen=True)
class Tack(_OnBaseLaw):
    """Adhesion/tack: tension across the interface up to a strength, then debonding.

    Normal traction (p > 0 compression, p < 0 tension), g = g_eff:

        p = k_n (-g)                                   g < 0         (penalty)
        p = -k_a g                                     0 <= g < g_1  (bonded, g_1 = sigma_max/k_a)
        p = -sigma_max (g_f - g)/(g_f - g_1)           g_1 <= g < g_f (debonding)
        p = 0                                          g >= g_f

    a bilinear traction-separation law, continuous so that Newton can follow a peel. k_a
    defaults to the penalty k_n. The law is reversible (no damage variable carried over
    increments): re-approaching plies bond again, and a surface within g_f of the tool is
    attracted even if it never touched - a free blank placed inside that range snaps in,
    which Newton may not follow (start blanks touching the tool, g = 0, or beyond g_f).
    Friction comes from ``base`` with the compressive part of p (zero in tension). The fibre-placement paper
    uses an adhesion model for the binder "based on an educated guess"; the preset is a
    placeholder of that kind.
    """

    base: InterfaceLaw = None
    strength_MPa: float = 5e-3
    opening_mm: float = 0.1
    stiffness_N_mm3: float | None = None

    name = "tack"
    source = "the fibre-placement paper sec. 4 (binder adhesion), the wet-moulding paper eq. (1) (tension state)"
    PRESETS = {"fibre_placement_binder_placeholder": {"strength_MPa": 5e-3, "opening_mm": 0.1}}

    def __post_init__(self):
        if self.base is None:
            raise ValueError("Tack needs a base (tangential) law")
        if self.strength_MPa < 0 or self.opening_mm <= 0:
            raise ValueError("strength >= 0 MPa and opening > 0 mm")
        if self.stiffness_N_mm3 is not None and self.strength_MPa / self.stiffness_N_mm3 >= self.opening_mm:
            raise ValueError("the bonded range strength/stiffness must be smaller than the opening")

    @property
    def contact_range_mm(self):
        return self.opening_mm

    def _g1(self, k_n):
        k_a = k_n if self.stiffness_N_mm3 is None else self.stiffness_N_mm3
        g1 = self.strength_MPa / k_a
        if g1 >= self.opening_mm:
            raise ValueError("tack: strength/stiffness must be smaller than the opening")
        return k_a, g1

    def normal_pressure(self, gap_eff, k_n, gap_rate=None):
        k_a, g1 = self._g1(k_n)
        soft = -self.strength_MPa * (self.opening_mm - gap_eff) / (self.opening_mm - g1)
        return ufl.conditional(ufl.lt(gap_eff, 0.0), -k_n * gap_eff,
                               ufl.conditional(ufl.lt(gap_eff, g1), -k_a * gap_eff,
                                               ufl.conditional(ufl.lt(gap_eff, self.opening_mm), soft, 0.0)))

    def normal_traction_np(self, gap, gap_rate=0.0, k_n=None):
        k_a, g1 = self._g1(k_n)
        g = np.asarray(gap, float)
        soft = -self.strength_MPa * (self.opening_mm - g) / (self.opening_mm - g1)
        return np.where(g < 0, -k_n * g, np.where(g < g1, -k_a * g, np.where(g < self.opening_mm, soft, 0.0)))

    def critical_stress(self, pressure, **kw):
        return self.base.critical_stress(pressure, **kw)

    def analytic_stress(self, pressure, slip_rate, temperature=20.0, **kw):
        return self.base.analytic_stress(pressure, slip_rate, temperature, **kw)


# ----------------------------------------------------------------------------- registry
LAWS: dict[str, type[InterfaceLaw]] = {cls.name: cls for cls in (
    TableCoulomb, PenaltyCoulomb, PenaltyPolymer, PenaltyCoulombPolymer, HerseyLubricated, CrossCoulombAdhesion)}
WRAPPERS: dict[str, type[InterfaceLaw]] = {"orientation": OrientationDependent, "tack": Tack}


def with_parameters(law, **changes):
    """A copy of ``law`` with some parameters changed (laws are frozen dataclasses)."""
    return replace(law, **changes)
