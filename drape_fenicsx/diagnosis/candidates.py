"""Candidate missing physics: mechanisms, their library laws (forms) and the forward-model interface.

A *mechanism* is what a discrepancy follows: the variable and region through which a missing
effect acts (friction that changes with slip rate, shear stiffening beyond an onset angle,
clamp slip that grows with the line load, ...). The diagnosis names the mechanism first, from
a shape-flexible version of it (a few monotone basis functions of that variable, supplied by
the forward model), and only then compares the parametric laws of the library that express it
(its *forms*): the named physics depends on which variable and region the mismatch follows,
not on the exact formula (``engine``).

A *candidate* is one term written as

    f(theta, phi)      with  f(theta, phi_null) = the baseline model,

theta the baseline's calibrated parameters and phi the candidate's parameters, switched off
at ``phi_null`` (usually 0, a bound). Each ``Candidate`` carries

* ``key``: library name; ``title`` and ``description``: plain language for the report;
* ``mechanism``: the key of its mechanism (``MECHANISMS``);
* ``parameters``: the tested parameters (``calibration.Parameter``; ``initial`` = null value;
  bounds = the admissible range; one-sided when the null sits on a bound);
* ``nuisance``: parameters that only exist when the term is on (a locking onset angle, the
  knee curvature of a softening law): held at trial values (``grid``) for the score test and
  freed in the refit, where they count in the BIC and the likelihood-ratio degrees of freedom;
* ``project_term``: the project code that implements the term in the full model;
* ``flexible``: True for the shape-flexible term of a mechanism (key ``flex:<mechanism>``);
* ``consent``: the name of a test condition the term contradicts unless the user allows it
  (``[diagnosis] consent = [...]``), e.g. a clamp rotation on a clamp declared rigid.

A mechanism of kind ``artefact`` stands for the test set-up rather than the material (a
load-cell tare, a clamp rotation), and so does a law marked ``decoy`` within a physical
mechanism (drag of the rig, quadratic in speed, is a law of the speed dependence): the verdict
marks them as decoys. Kind ``input`` stands for an error in a stated input (an areal weight).

Forward models declare the candidates they can express (``forward.candidates``, bound with
model-specific scales and the flexible terms on the model's own variable ranges) and implement
``predict(theta, terms)`` where ``terms`` maps candidate key -> parameter vector (tested +
nuisance); absent keys are switched off. Adding physics to the diagnosis = a library entry here
(and a mechanism, if it is a new one) + its implementation in the forward models.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from drape_fenicsx.calibration.core import Parameter


@dataclass(frozen=True)
class Mechanism:
    key: str
    title: str
    acts_through: str          # the variable and region the discrepancy follows
    kind: str = "physics"      # physics | artefact (test set-up: a decoy) | input (a stated input is wrong)


MECHANISMS: dict[str, Mechanism] = {m.key: m for m in [
    Mechanism("rate", "rate-dependent friction", "slip rate"),
    Mechanism("pressure", "pressure-dependent friction coefficient", "contact pressure"),
    Mechanism("temperature", "temperature dependence", "temperature"),
    Mechanism("orientation", "orientation-dependent friction", "relative fibre angle across the interface"),
    Mechanism("adhesion", "adhesion / tack", "a stress present at zero contact pressure"),
    Mechanism("weight", "self-weight error", "the self-weight load", kind="input"),
    Mechanism("large_shear", "shear stiffening at large shear angles", "shear angle beyond an onset"),
    Mechanism("small_shear", "initial shear rigidity (yarn crossover friction)", "small shear angles"),
    Mechanism("shear_rate", "rate-dependent (viscous) shear", "shear rate (test speed)"),
    Mechanism("offset", "force offset / load-cell tare", "a constant shift", kind="artefact"),
    Mechanism("specimen_size", "specimen-size effect (clamp slip / zone-boundary bending)",
              "grip force per clamp width, specimen size"),
    Mechanism("bending_curvature", "nonlinear (softening) bending", "curvature"),
    Mechanism("clamp", "clamp compliance", "a rigid rotation of the whole specimen", kind="artefact"),
    Mechanism("holder", "blank-holder force loss", "the end of the stroke"),
    Mechanism("sequence", "drift or wear over the test sequence", "the measurement order", kind="artefact"),
]}


@dataclass(frozen=True)
class Candidate:
    key: str
    title: str
    description: str
    parameters: tuple
    nuisance: tuple = ()
    project_term: str = ""
    decoy: bool = False
    signature: str = ""  # what the term does to the observables, for the "reason" sentence
    grid: tuple = ()     # trial values of the first nuisance parameter (score test: max over the grid,
                         # Bonferroni x len(grid); the refit starts from the best one)
    mechanism: str = ""
    flexible: bool = False
    consent: str = ""    # test condition this term contradicts unless the user allows it

    @property
    def null(self) -> np.ndarray:
        return np.array([p.initial for p in self.parameters], float)

    @property
    def nuisance_values(self) -> np.ndarray:
        return np.array([p.initial for p in self.nuisance], float)

    @property
    def q(self) -> int:
        return len(self.parameters)

    @property
    def one_sided(self) -> list[bool]:
        return [bool(p.initial == p.lower or p.initial == p.upper) for p in self.parameters]

    @property
    def kind(self) -> str:
        m = MECHANISMS.get(self.mechanism)
        return m.kind if m is not None else "physics"

    def off(self) -> np.ndarray:
        """Full parameter vector (tested + nuisance) of the switched-off term."""
        return np.concatenate([self.null, self.nuisance_values])

    def with_bounds(self, **changes) -> "Candidate":
        """Copy with parameters replaced: changes = {name: dict(initial=..., lower=..., ...)}."""
        def upd(ps):
            return tuple(dataclasses.replace(p, **changes.get(p.name, {})) for p in ps)
        return dataclasses.replace(self, parameters=upd(self.parameters), nuisance=upd(self.nuisance))

    def describe(self) -> dict:
        return {"key": self.key, "title": self.title, "description": self.description,
                "mechanism": self.mechanism, "flexible": self.flexible, "kind": self.kind,
                "project_term": self.project_term, "decoy_for_this_test": self.decoy,
                "parameters": [{"name": p.name, "unit": p.unit, "null": p.initial, "bounds": [p.lower, p.upper],
                                "description": p.description} for p in self.parameters],
                "nuisance": [{"name": p.name, "unit": p.unit, "held_at": p.initial, "bounds": [p.lower, p.upper]}
                             for p in self.nuisance]}


def _p(name, unit, typical, lower=0.0, upper=math.inf, initial=0.0, description=""):
    return Parameter(name, float(initial), float(lower), float(upper), unit, typical=float(typical),
                     description=description)


# ----------------------------------------------------------------------------- library
# Typical sizes below set finite-difference steps and are overridden per forward model where the
# scale differs; bounds are the physically admissible ranges. Sources: the Hersey law of
# lubricated friction (thermoforming of woven prepreg), the polymer-film friction law of the
# AniForm dry-fibre-placement study, the orientation factor of the wet compression moulding
# study (-30 % at +-45 deg), Cao et al. (2008) for the bias extension.
LIBRARY: dict[str, Candidate] = {c.key: c for c in [
    Candidate("rate_friction", "rate-dependent (viscous) friction",
              "the friction stress grows with slip rate: a lubricating binder/resin film adds a viscous "
              "stress eta_eff * v independent of the contact pressure (Hersey law)",
              (_p("c_visc", "MPa s/mm", 1e-3, description="viscous friction coefficient (C1/A_test) eta"),),
              project_term="forms.interface_laws.HerseyLubricated", signature="grows with slip rate",
              mechanism="rate"),
    Candidate("hydrodynamic_pressure", "pressure-dependent hydrodynamic friction",
              "a shear-thinning polymer film whose viscous stress scales with (p + p0)^b and the film shear "
              "rate v/h (polymer-film friction law, Cross viscosity): a rate effect that is larger at high "
              "contact pressure",
              (_p("a_eta", "MPa^(1-b) s", 1e-4, description="a * eta_0 of the polymer term"),),
              project_term="forms.interface_laws.PenaltyPolymer",
              signature="grows with slip rate, more at high pressure", mechanism="rate"),
    Candidate("temperature_friction", "temperature-dependent friction",
              "the friction coefficient changes linearly with temperature around the reference temperature "
              "(binder softening; temperature tables of every interface law)",
              (_p("dmu_dT", "1/degC", 1e-3, lower=-0.05, upper=0.05, description="d mu / dT"),),
              project_term="forms.interface_laws.PenaltyCoulomb(mu=Table1D over T)",
              signature="changes with temperature", mechanism="temperature"),
    Candidate("adhesion", "adhesion / tack (pressure-independent shear stress)",
              "a binder/tack shear stress tau_0 present at zero contact pressure (the tau_0 of the polymer-film "
              "law; adhesive normal laws)", (_p("tau0", "MPa", 1e-3, description="adhesive shear stress"),),
              project_term="forms.interface_laws.PenaltyPolymer(tau0) / Tack",
              signature="constant stress, relatively largest at low pressure", mechanism="adhesion"),
    Candidate("orientation_friction", "orientation-dependent interface friction",
              "friction depends on the relative fibre angle across the interface: scaled by "
              "1 - r sin^2(2 dtheta) (30 % less at +-45 deg in wet compression moulding)",
              (_p("reduction", "-", 0.05, lower=-0.9, upper=0.9, description="reduction at 45 deg"),),
              project_term="forms.interface_laws.OrientationDependent",
              signature="differs between fibre orientations", mechanism="orientation"),
    Candidate("pressure_friction", "pressure-dependent friction coefficient",
              "mu decreases or increases linearly with the contact pressure (mu = mu0 + mu_p p)",
              (_p("mu_p", "1/MPa", 0.1, lower=-5.0, upper=5.0, description="d mu / dp"),),
              project_term="forms.interface_laws.TableCoulomb (pressure column)",
              signature="changes with contact pressure", mechanism="pressure"),
    Candidate("velocity_squared_drag", "inertial drag proportional to v^2",
              "a force quadratic in speed, as aerodynamic or inertial drag of the rig would give",
              (_p("c_v2", "N s^2/mm^2", 1e-3, description="drag coefficient"),), decoy=True,
              signature="grows with the square of the speed", mechanism="rate"),
    Candidate("gravity", "gravity / self-weight (areal weight error)",
              "the self-weight of the fabric is larger than assumed (areal weight scaled by 1 + w_rel)",
              (_p("w_rel", "-", 0.05, lower=-0.5, upper=2.0, description="relative weight error"),),
              project_term="process.gravity, plies.areal_weight_g_m2", signature="scales the self-weight load",
              mechanism="weight"),
    Candidate("nonlinear_shear", "nonlinear shear stiffening (|gamma|^5 term)",
              "the in-plane shear stress grows faster than the baseline polynomial at large shear: "
              "an additional c5 |gamma|^5 term (materials.ShearLaw polynomial)",
              (_p("c5", "N/mm", 1e-3, description="coefficient of |gamma|^5"),),
              project_term="materials.ShearLaw(polynomial)", signature="grows at large shear angles",
              mechanism="large_shear"),
    Candidate("shear_locking", "shear locking",
              "beyond a locking angle the yarns jam and the shear stress rises steeply "
              "(materials.ShearLaw locking_angle_deg / locking_stiffness, cubic energy)",
              (_p("k_lock", "N/mm", 0.1, description="locking stiffness"),),
              nuisance=(_p("lock_angle_deg", "deg", 1.0, lower=20.0, upper=70.0, initial=40.0,
                           description="locking onset angle"),),
              project_term="materials.ShearLaw(locking_angle_deg, locking_stiffness)", grid=(30.0, 40.0, 50.0),
              signature="appears abruptly beyond a shear angle", mechanism="large_shear"),
    Candidate("area_locking", "area locking (transverse compaction)",
              "the fabric resists area reduction beyond a compaction limit: extra shear stress "
              "k_a (cos g0 - cos g)_+^2 (fibre compression in forms/membrane.py)",
              (_p("k_area", "N/mm", 0.1, description="compaction stiffness"),),
              nuisance=(_p("area_angle_deg", "deg", 1.0, lower=20.0, upper=70.0, initial=45.0,
                           description="angle at which compaction starts"),),
              project_term="materials fibre compression (transverse)", grid=(35.0, 45.0, 55.0),
              signature="appears beyond a shear angle", mechanism="large_shear"),
    Candidate("crossover_friction", "frictional shear at yarn crossovers (initial shear rigidity)",
              "a yield-like shear stress tau_f tanh(gamma / gamma_f) from friction between the yarns at their "
              "crossovers: stiff at small shear, then a plateau",
              (_p("tau_f", "N/mm", 1e-3, description="crossover friction stress resultant"),),
              nuisance=(_p("gamma_f_deg", "deg", 0.5, lower=0.5, upper=30.0, initial=5.0,
                           description="shear angle of the transition"),),
              project_term="(not yet a material option: diagnosis candidate only)", grid=(2.0, 5.0, 10.0),
              signature="stiff initial response that saturates at small shear", mechanism="small_shear"),
    Candidate("rate_shear", "rate-dependent (viscous) shear",
              "the shear stress has a viscous part eta_s * dgamma/dt (resin/binder viscosity; "
              "WovenFabric.viscosity in rate form)",
              (_p("eta_s", "N s/mm", 1e-3, description="shear viscosity per unit width"),),
              project_term="materials.WovenFabric(viscosity)", signature="grows with the test speed",
              mechanism="shear_rate"),
    Candidate("temperature_shear", "temperature-dependent shear stiffness (matrix viscosity)",
              "the shear stiffness changes with temperature: tau scaled by 1 + beta (T - T_ref)",
              (_p("beta_T", "1/degC", 1e-3, lower=-0.02, upper=0.05, description="relative change per degC"),),
              project_term="materials.ShearLaw with temperature table", signature="changes with temperature",
              mechanism="temperature"),
    Candidate("force_offset", "force offset / load-cell tare",
              "a constant force added to every reading (preload, tare error)",
              (_p("F0", "N", 0.1, lower=-100.0, upper=100.0, description="constant force"),), decoy=True,
              signature="constant shift", mechanism="offset"),
    Candidate("specimen_slip", "yarn slip at the clamps (series compliance)",
              "part of the crosshead displacement is lost to yarns slipping in and near the clamps: "
              "d = d_specimen + c_w F / W (characterisation.specimen_slip); the same slip is a larger share "
              "of a short specimen, so it makes the shear response depend on the specimen size",
              (_p("c_w", "mm^2/N", 10.0, description="slip per line load F/W"),),
              project_term="characterisation.specimen_slip.SpecimenSlip (BiasExtensionTest slip_compliance)",
              signature="softens the curve in proportion to the force, more for short specimens",
              mechanism="specimen_size"),
    Candidate("boundary_bending", "fibre bending at the zone boundaries (second-gradient energy)",
              "the yarns bend where the shear angle jumps between zones A, B and C; their in-plane bending "
              "stiffness adds an energy per unit length of zone boundary (boundary layers of a second-gradient "
              "membrane): relatively larger for small specimens",
              (_p("beta_b", "N", 0.01, description="boundary-layer energy per length per rad^2"),),
              project_term="(diagnosis candidate only; no FE second-gradient term yet)",
              signature="stiffens small specimens more than large ones", mechanism="specimen_size"),
    Candidate("nonlinear_bending", "nonlinear (softening) bending",
              "the bending stiffness drops beyond a knee curvature (binder breaking up: "
              "bending_laws.SofteningMoment, D_inf = (1 - s) D0)",
              (_p("soft", "-", 0.05, upper=0.98, description="relative stiffness loss beyond the knee"),),
              nuisance=(_p("kappa_c", "1/mm", 1e-4, lower=1e-5, upper=1.0, initial=5e-3,
                           description="knee curvature"),),
              project_term="bending_laws.SofteningMoment", grid=(5e-4, 1.5e-3, 5e-3),
              signature="grows with curvature", mechanism="bending_curvature"),
    Candidate("temperature_bending", "temperature-dependent bending stiffness",
              "the bending stiffness changes with temperature (binder softening): D(T) = D exp(-b (T - T_ref))",
              (_p("b_T", "1/degC", 1e-3, lower=-0.05, upper=0.1, description="exponential softening rate"),),
              project_term="bending_laws (per-temperature stiffness)", signature="changes with temperature",
              mechanism="temperature"),
    Candidate("clamp_rotation", "clamp compliance",
              "the clamp rotates by an angle proportional to the clamp moment",
              (_p("c_clamp", "rad/(N mm/mm)", 1e-3, description="clamp rotation per unit moment"),), decoy=True,
              signature="rigid rotation of the whole specimen", mechanism="clamp", consent="clamp_rotation"),
    Candidate("holder_force_loss", "blank-holder force loss",
              "the blank-holder force decays linearly during the stroke (pneumatic/hydraulic loss): "
              "F(t) = F0 (1 - l t / t_end)",
              (_p("loss", "-", 0.05, upper=0.9, description="fraction of the force lost at the end"),),
              project_term="tools.motion.force_table", signature="grows towards the end of the stroke",
              mechanism="holder"),
    Candidate("friction_drift", "friction drift over the test sequence (wear / run-in)",
              "the friction stress changes steadily from the first measurement to the last: scaled by "
              "1 - w (n - n_first) / (n_last - n_first), n the measurement order (wear of the strip or the "
              "plates, run-in, binder or debris building up on the plates)",
              (_p("w", "-", 0.02, lower=-0.9, upper=0.9, description="relative friction change over the series"),),
              project_term="(a test artefact: repeat on fresh specimens, or randomise and record the order)",
              signature="changes with the measurement order", mechanism="sequence"),
]}


def candidate(key: str, decoy: bool | None = None, **bounds) -> Candidate:
    """A library candidate, optionally with model-specific parameter changes and decoy flag."""
    if key not in LIBRARY:
        raise KeyError(f"unknown candidate {key!r}; library: {', '.join(LIBRARY)}")
    c = LIBRARY[key].with_bounds(**bounds) if bounds else LIBRARY[key]
    return dataclasses.replace(c, decoy=c.decoy if decoy is None else bool(decoy))


# ----------------------------------------------------------------------------- flexible terms
def ramps(z, knots) -> np.ndarray:
    """Monotone basis (n, q) on the variable z: smooth ramps between consecutive knots.

    R_j(z) = S((z - k_{j-1}) / (k_j - k_{j-1})), j = 1..q, with S the C1 smoothstep clipped
    to [0, 1] (0 below k_{j-1}, 1 above k_j). Any non-negative combination is non-decreasing,
    and the q functions together span steps, ramps and S-shapes at the resolution of the knots.
    """
    z = np.asarray(z, dtype=float)
    k = np.asarray(knots, dtype=float)
    out = np.empty(z.shape + (k.size - 1,))
    for j in range(1, k.size):
        t = np.clip((z - k[j - 1]) / (k[j] - k[j - 1]), 0.0, 1.0)
        out[..., j - 1] = t * t * (3.0 - 2.0 * t)
    return out


def hinges(z, knots, z_max) -> np.ndarray:
    """Convex, increasing basis (n, q) beyond an onset: ((z - k_j)_+ / (z_max - k_j))^2."""
    z = np.asarray(z, dtype=float)
    out = np.empty(z.shape + (len(knots),))
    for j, k in enumerate(knots):
        out[..., j] = (np.maximum(z - k, 0.0) / max(z_max - k, 1e-12)) ** 2
    return out


def flexible(mechanism: str, q: int, unit: str, typical: float, sign: int = 1, description: str = "",
             what: str = "", nuisance: tuple = (), grid: tuple = ()) -> Candidate:
    """The shape-flexible term of a mechanism: q basis coefficients (sign +1: >= 0, -1: <= 0, 0: free),
    optionally with nuisance parameters (e.g. an exponent of a scaling) tried on ``grid``."""
    lo, hi = (0.0, math.inf) if sign > 0 else ((-math.inf, 0.0) if sign < 0 else (-math.inf, math.inf))
    m = MECHANISMS[mechanism]
    pars = tuple(_p(f"a{j + 1}", unit, typical, lower=lo, upper=hi, description=f"coefficient {j + 1} of {what}")
                 for j in range(q))
    suffix = "-" if sign < 0 else ""
    return Candidate(f"flex:{mechanism}{suffix}", f"{m.title} (shape-flexible{', decreasing' if sign < 0 else ''})",
                     description or f"a monotone spline in {m.acts_through}: {what}", pars, nuisance=tuple(nuisance),
                     grid=tuple(grid), mechanism=mechanism, flexible=True, decoy=m.kind == "artefact",
                     signature=f"follows {m.acts_through}")


def monotone_pair(mechanism: str, q: int, unit: str, typical: float, **kw) -> list[Candidate]:
    """The increasing (``flex:<mechanism>``) and decreasing (``flex:<mechanism>-``) flexible terms."""
    return [flexible(mechanism, q, unit, typical, sign=+1, **kw), flexible(mechanism, q, unit, typical, sign=-1, **kw)]


def flex_coefficients(terms: dict, mechanism: str):
    """The coefficient vector of a mechanism's flexible term in ``terms`` (either direction), or None."""
    a = terms.get(f"flex:{mechanism}")
    b = terms.get(f"flex:{mechanism}-")
    if a is None and b is None:
        return None
    if a is None:
        return np.asarray(b, float)
    return np.asarray(a, float) if b is None else np.asarray(a, float) + np.asarray(b, float)


@dataclass
class ForwardModel:
    """Base class of the diagnosing forward models (see module docstring).

    Subclasses set ``parameters`` (baseline, list of Parameter), ``candidates`` (list of bound
    ``Candidate``, forms and flexible terms), ``observations`` (list of
    ``recordings.Observation``, the order of the prediction vector) and implement
    ``predict(theta, terms)``. Optional: ``stated_inputs()`` -> {name: (value, unit, what)} with
    ``with_inputs(**values)`` (a copy predicting with changed inputs), for the identifiability
    of the inputs the user states (``inputs``); ``design_changes()`` for the experiment that
    would separate confounded mechanisms (``design``).
    """

    name: str = "model"
    parameters: list = field(default_factory=list)
    candidates: list = field(default_factory=list)
    observations: list = field(default_factory=list)
    inputs: dict = field(default_factory=dict)          # stated inputs: name -> value
    INPUTS = {}                                         # name -> (unit, what) of the stated inputs

    def predict(self, theta, terms: dict | None = None) -> np.ndarray:  # pragma: no cover - interface
        raise NotImplementedError

    def stated_inputs(self) -> dict:
        return {k: (self.inputs[k], *self.INPUTS[k]) for k in self.INPUTS if k in self.inputs}

    def conditions_of(self, o) -> dict:
        """The conditions of recording ``o`` as the model uses them, its defaults filled in (the
        discrepancy test then sees a condition that only some recordings state)."""
        return dict(o.conditions)

    def with_inputs(self, **values) -> "ForwardModel":
        """A copy predicting with changed stated inputs (``inputs``)."""
        import copy

        other = copy.copy(self)
        other.inputs = {**self.inputs, **values}
        return other

    def with_observations(self, observations) -> "ForwardModel":
        """A copy predicting other (e.g. hypothetical) recordings."""
        import copy

        other = copy.copy(self)
        other.observations = list(observations)
        return other

    def candidate(self, key: str) -> Candidate:
        for c in self.candidates:
            if c.key == key:
                return c
        raise KeyError(key)
