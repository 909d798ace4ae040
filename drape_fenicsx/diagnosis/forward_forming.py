"""Part-level forward model: the FE forming engine on a (coarse) hemisphere, linearised.

Recordings (``test = "forming"``): the punch force vs stroke (curve, x = stroke mm, y = N),
draw-in at points of the blank edge (field, reference frame, mm), shear angle at points of the
formed part (field, formed frame, deg) and 3D-scan points of the formed surface (field
``scan``: registration only). Condition ``punch_speed_mm_s`` (one FE run per distinct speed).

Forward model. ``run_forming`` builds the case of ``demos/hemisphere.toml`` (or any single-ply
rectangle case) with the one builder (``drape_fenicsx.case.build``) from the case with typed
overrides, its friction law and shear scale as ``fem.Constant`` s, so every run reuses the same
compiled forms (only the mesh and the Constants change):

* friction on every tool (``DiagnosisFriction``, an ``InterfaceLaw``):
      tau = (mu + dmu_dT (T - T_ref)) p + c_visc |v_slip|   (viscous part only in contact)
  i.e. Coulomb, ``temperature_friction`` (mu as a function of the ply temperature field, like a
  Table1D-in-T coefficient) and ``rate_friction`` (the Hersey form of the thermoforming paper);
* shear: the case's shear law scaled by s_shear (1 + beta_T (T - T_ref)) (``temperature_shear``);
* blank-holder force F(t) = F0 (1 - loss t / t_end) (``holder_force_loss``);
* gravity scaled by 1 + w_rel (``gravity``: a decoy - the self-weight of a ply is tiny here).

Baseline parameters: mu and s_shear. The temperature field of the process (a centre-to-edge
profile from ``thermal.centre_to_edge``) is known to the diagnosing model - whether friction
depends on it is the question. Sensitivities are finite differences of full FE runs
(``LinearisedForming``: 1 + k + sum q runs per speed, cached on disk), and the diagnosis works
on that linearisation; the improved model is re-run once with the FE engine to check it.

Field values are mapped by nearest point: draw-in in the reference frame (boundary nodes),
shear at cell centres of the deformed mesh after the rigid registration offset estimated
from the scan points (``recordings.register``). Under MPI every rank gathers the owned values.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

import numpy as np
from mpi4py import MPI

from drape_fenicsx.calibration.core import Parameter
from drape_fenicsx.diagnosis import recordings as rec
from drape_fenicsx.diagnosis.candidates import ForwardModel, candidate

DEFAULT_CASE = Path(__file__).resolve().parents[2] / "demos" / "hemisphere.toml"
PARAM_NAMES = ("mu", "s_shear", "dmu_dT", "c_visc", "loss", "beta_T", "w_rel")
NULL = {"mu": 0.2, "s_shear": 1.0, "dmu_dT": 0.0, "c_visc": 0.0, "loss": 0.0, "beta_T": 0.0, "w_rel": 0.0}
TERM_PARAM = {"temperature_friction": "dmu_dT", "rate_friction": "c_visc", "holder_force_loss": "loss",
              "temperature_shear": "beta_T", "gravity": "w_rel"}


def _interface_base():
    from drape_fenicsx.forms.interface_laws import InterfaceLaw

    return InterfaceLaw


class DiagnosisFriction(_interface_base()):
    """tau = (mu + dmu_dT (T - T_ref)) p + c_visc v (contact only); Constants: no recompiles."""

    name = "diagnosis_friction"
    source = "Coulomb + temperature-dependent mu + Hersey viscous term (the thermoforming paper eqs. 10-11)"

    def __init__(self, mesh, T_ref_C):
        from dolfinx import fem

        self.mu = fem.Constant(mesh, 0.2)
        self.dmu_dT = fem.Constant(mesh, 0.0)
        self.c_visc = fem.Constant(mesh, 0.0)
        self.T_ref = float(T_ref_C)

    def critical_stress(self, pressure, slip_rate=None, temperature=None, gap=None, **kw):
        import ufl

        from drape_fenicsx.forms.interface_laws import _in_contact

        mu = ufl.max_value(self.mu + self.dmu_dT * (temperature - self.T_ref), 0.0)
        visc = self.c_visc * slip_rate
        if gap is not None:
            visc = ufl.conditional(_in_contact(gap), visc, 0.0)
        return mu * pressure + visc

    def analytic_stress(self, pressure, slip_rate, temperature=20.0):
        mu = max(float(self.mu.value) + float(self.dmu_dT.value) * (temperature - self.T_ref), 0.0)
        return mu * np.asarray(pressure) + float(self.c_visc.value) * np.asarray(slip_rate)


class _ScaledShear:
    """The shear law times s (1 + beta (T - T_ref)); s, beta and T are read from ``holder`` when the
    forms are built (they live on the blank's mesh, which is built with this law)."""

    def __init__(self, law, T_ref, holder):
        self.law, self.T_ref, self.holder = law, T_ref, holder

    def energy(self, gamma):
        h = self.holder
        return h["scale"] * (1.0 + h["beta"] * (h["T"] - self.T_ref)) * self.law.energy(gamma)

    def __getattr__(self, item):
        return getattr(self.law, item)


@dataclasses.dataclass(frozen=True)
class FormingSettings:
    case_file: str = str(DEFAULT_CASE)
    element_size_mm: float = 10.0
    max_stroke_increment_mm: float = 5.0   # max increment = this / punch speed
    stroke_fraction: float = 0.95          # stop at this fraction of the stroke (robust end of contact)
    holder_force_N: float | None = None    # override of the blank-holder force (None: the case's)
    T_centre_C: float = 100.0
    T_edge_C: float = 100.0
    T_ref_C: float = 100.0

    @property
    def uniform_reference_temperature(self) -> bool:
        return self.T_centre_C == self.T_edge_C == self.T_ref_C

    def key(self, params: dict, speed: float) -> str:
        blob = json.dumps([dataclasses.asdict(self), {k: round(float(v), 12) for k, v in sorted(params.items())},
                           round(float(speed), 9)], sort_keys=True)
        return hashlib.sha1(blob.encode()).hexdigest()[:16]


def _gather(comm, a):
    parts = comm.allgather(np.asarray(a))
    return np.concatenate(parts) if parts else np.asarray(a)


def run_forming(settings: FormingSettings, params: dict, speed_mm_s: float, comm=MPI.COMM_WORLD,
                cache_dir=None) -> dict:
    """One FE forming run; returns gathered raw outputs (history, nodal and cell fields).

    A run that stops (``ConvergenceError``) is repeated once with half the maximum increment.
    """
    from drape_fenicsx.errors import ConvergenceError

    p = {**NULL, **params}
    key = settings.key(p, speed_mm_s)
    if cache_dir is not None:
        f = Path(cache_dir) / f"forming_{key}.npz"
        if f.is_file():
            with np.load(f, allow_pickle=False) as z:
                return {k: z[k] for k in z.files}
    try:
        out = _run_forming(settings, p, speed_mm_s, comm, 1.0)
    except ConvergenceError:
        out = _run_forming(settings, p, speed_mm_s, comm, 0.5)
    if cache_dir is not None and comm.rank == 0:
        Path(cache_dir).mkdir(parents=True, exist_ok=True)
        np.savez(Path(cache_dir) / f"forming_{key}.npz", **out)
    comm.barrier()
    return out


def _run_forming(settings, p, speed_mm_s, comm, inc_factor):
    from dolfinx import fem

    from drape_fenicsx.case import load_case
    from drape_fenicsx.case.build import build_blank, build_simulation, build_tools, stroke_end_time

    case = load_case(settings.case_file)
    stroke_tool = case.process.stroke_tool
    speed = float(speed_mm_s)
    max_inc = inc_factor * float(settings.max_stroke_increment_mm) / speed
    start = case.tool(stroke_tool).motion.start_s
    changes = {"mesh.element_size_mm": float(settings.element_size_mm),
               "solver.max_increment_s": max_inc,
               "solver.initial_increment_s": min(max_inc, case.solver.initial_increment_s),
               "solver.relaxed_residual_N": 0.0,  # finite-difference sensitivities need tight convergence
               f"tools.{stroke_tool}.motion.speed_mm_s": speed,
               "process.end_time_s": start + settings.stroke_fraction * case.process.stroke_mm / speed,
               # the process temperature field, known to the diagnosing model
               "temperature": {"kind": "centre_to_edge", "centre_C": settings.T_centre_C,
                               "edge_C": settings.T_edge_C},
               "process.gravity_mm_s2": [g * (1.0 + float(p["w_rel"])) for g in case.process.gravity_mm_s2]}
    if settings.holder_force_N is not None:
        changes.update({f"tools.{t.name}.motion.force_N": float(settings.holder_force_N)
                        for t in case.tools if t.motion.control == "force"})
    case = case.updated(changes)
    if p["loss"] != 0.0:  # F(t) = F0 (1 - loss t / t_end)
        t_end = stroke_end_time(case) if case.process.end_time_s is None else case.process.end_time_s
        tables = {}
        for spec, tool in zip(case.tools, build_tools(case)):
            if tool.control == "force":
                F0 = float(tool.force(0.0))
                tables[f"tools.{spec.name}.motion.force_table"] = {"x": [0.0, t_end],
                                                                   "y": [F0, F0 * (1.0 - float(p["loss"]))]}
        case = case.updated(tables)
    # shear scale and friction law as Constants: every run re-uses the same compiled forms
    ps = case.plies[0]
    holder = {}
    mat = case.materials[ps.material].build(ps.material)
    mat = dataclasses.replace(mat, shear=_ScaledShear(mat.shear, settings.T_ref_C, holder))
    blank = build_blank(case, comm, materials={ps.material: mat})
    holder.update(scale=fem.Constant(blank.mesh, float(p["s_shear"])), beta=fem.Constant(blank.mesh, float(p["beta_T"])),
                  T=blank.temperature)
    law = DiagnosisFriction(blank.mesh, settings.T_ref_C)
    law.mu.value, law.dmu_dT.value, law.c_visc.value = float(p["mu"]), float(p["dmu_dT"]), float(p["c_visc"])
    tools = [dataclasses.replace(t, interface=law) for t in build_tools(case)]
    sim = build_simulation(case, comm, blank=blank, tools=tools, write=False, progress=False, per_ply=False)
    model, ply, msh = sim.model, blank, blank.mesh
    summary = sim.run()
    model.update_output_fields()
    sim.draw_in.update()
    # nodal: reference and deformed positions, draw-in (boundary)
    V = ply.V
    nloc = V.dofmap.index_map.size_local
    X = V.tabulate_dof_coordinates()[:nloc]
    U = ply.u.x.array.reshape(-1, 3)[:nloc]
    Q = sim.draw_in.Q
    nq = Q.dofmap.index_map.size_local
    XQ = Q.tabulate_dof_coordinates()[:nq]
    bq = sim.draw_in.boundary[:nq]
    di = sim.draw_in.field.x.array[:nq]
    # cells: deformed centres and shear angle (DG0), plus barycentric sub-points for the scan surface
    tdim = msh.topology.dim
    ncell = msh.topology.index_map(tdim).size_local
    cd = np.array([V.dofmap.cell_dofs(c) for c in range(ncell)])
    Xall = V.tabulate_dof_coordinates()
    Uall = ply.u.x.array.reshape(-1, 3)
    P = Xall + Uall
    tri = P[cd]                                   # (ncell, 3, 3)
    centres = tri.mean(axis=1)
    shear = model.shear_angle_deg.x.array[:ncell].copy()
    bary = np.array([(a / 3, b / 3, 1 - (a + b) / 3) for a in range(4) for b in range(4 - a)])
    surf = np.einsum("bk,tkd->tbd", bary, tri).reshape(-1, 3)
    hist = sim.history
    out = {"stroke_mm": np.array([r["stroke_mm"] for r in hist]),
           "punch_force_N": np.array([abs(r[f"{case.process.stroke_tool}_force_N"]) for r in hist]),
           "X_ref": _gather(comm, X), "X_def": _gather(comm, X + U),
           "drawin_X": _gather(comm, XQ[bq]), "drawin_mm": _gather(comm, di[bq]),
           "cell_centres": _gather(comm, centres), "shear_deg": _gather(comm, shear),
           "surface": _gather(comm, surf), "wall_s": np.array(summary["wall_time_s"]),
           "increments": np.array(summary["increments"])}
    return out


def observe(raw: dict, obs, offset=None) -> np.ndarray:
    """Prediction of one recording from a raw run (nearest-point mapping for fields)."""
    if obs.kind == "curve":
        return np.interp(obs.x, raw["stroke_mm"], raw["punch_force_N"])
    if obs.quantity == "draw_in_mm":
        return rec.nearest_values(obs.coords[:, :2], raw["drawin_X"][:, :2], raw["drawin_mm"])
    if obs.quantity == "shear_angle_deg":
        return rec.nearest_values(obs.coords, raw["cell_centres"], raw["shear_deg"], offset)
    raise ValueError(f"forming: cannot predict a {obs.quantity!r} recording")


class LinearisedForming(ForwardModel):
    """Forming observables linearised in (mu, s_shear, candidate parameters) by FE finite differences.

    One FE run per distinct condition (punch_speed_mm_s, T_centre_C, T_edge_C; defaults from
    ``settings``) and parameter; temperature terms are skipped (zero column) for conditions at the
    uniform reference temperature, where they have no effect.
    """

    STEPS = {"mu": 0.02, "s_shear": 0.1, "dmu_dT": 1e-3, "c_visc": 2e-4, "loss": 0.2, "beta_T": 5e-3, "w_rel": 1.0}

    def __init__(self, observations, settings: FormingSettings = FormingSettings(), *, mu0=0.2, comm=MPI.COMM_WORLD,
                 cache_dir=None, candidates_keys=("temperature_friction", "rate_friction", "holder_force_loss",
                                                  "temperature_shear", "gravity"), log=None, model_error=True):
        super().__init__("forming (FE hemisphere, linearised by finite differences)")
        self.settings, self.comm, self.cache_dir = settings, comm, cache_dir
        self.scans = [o for o in observations if o.quantity in ("scan", "wrinkle")]
        self.observations = [o for o in observations if o.quantity not in ("scan", "wrinkle")]
        self.parameters = [Parameter("mu", float(mu0), 0.0, 1.0, "-", typical=0.05, description="Coulomb friction, all tools"),
                           Parameter("s_shear", 1.0, 0.1, 10.0, "-", typical=0.2, description="shear stiffness scale")]
        bounds = {"temperature_friction": {"dmu_dT": {"typical": 1e-3}}, "rate_friction": {"c_visc": {"typical": 2e-4}},
                  "holder_force_loss": {"loss": {"typical": 0.2}}, "temperature_shear": {"beta_T": {"typical": 5e-3}},
                  "gravity": {"w_rel": {"typical": 1.0}}}
        self.candidates = [candidate(k, decoy=True if k == "gravity" else None, **bounds[k]) for k in candidates_keys]
        self.conditions = sorted({self.condition(o) for o in self.observations})
        self.p0 = {"mu": float(mu0), "s_shear": 1.0}
        names = ["mu", "s_shear"] + [TERM_PARAM[k] for k in candidates_keys]
        self.names = names
        self.runs = 0
        self.log = log or (lambda *_: None)
        ref = {c: self._run({}, c) for c in self.conditions}
        self.registration = None
        if self.scans:
            sp = np.concatenate([o.coords for o in self.scans])
            self.registration = rec.register(sp, ref[self.condition(self.scans[0])]["surface"])
        self.offset = None if self.registration is None else self.registration.offset_mm
        self.f0 = self._observe(ref)
        cols = []
        for nme in names:
            h = self.STEPS[nme]
            runs = {}
            for c in self.conditions:
                if nme in ("dmu_dT", "beta_T") and self._settings(c).uniform_reference_temperature:
                    runs[c] = ref[c]  # T = T_ref everywhere: the term has no effect
                else:
                    runs[c] = self._run({nme: (self.p0.get(nme, NULL[nme])) + h}, c)
            cols.append((self._observe(runs) - self.f0) / h)
        self.J = np.column_stack(cols)
        self.ref = ref
        # discretisation-error floor: difference of the reference to a 1.25x coarser mesh, RMS per
        # recording (a heuristic error indicator; contact makes the convergence non-monotone)
        self.model_error = None
        if model_error:
            runs = {c: run_forming(dataclasses.replace(self._settings(c), element_size_mm=1.25 * settings.element_size_mm),
                                   {**NULL, **self.p0}, c[0], comm, cache_dir) for c in self.conditions}
            diff = self.f0 - self._observe(runs)
            me, k = [], 0
            for o in self.observations:
                me.append(np.full(o.size, float(np.sqrt(np.mean(diff[k:k + o.size] ** 2)))))
                k += o.size
            self.model_error = np.concatenate(me)
            self.model_error_method = ("discretisation error floor: RMS difference per recording between the "
                                       f"{settings.element_size_mm:g} mm and {1.25 * settings.element_size_mm:g} mm "
                                       "meshes, added to the noise in quadrature")

    def condition(self, o) -> tuple:
        c = o.conditions
        return (float(c.get("punch_speed_mm_s", 10.0)), float(c.get("T_centre_C", self.settings.T_centre_C)),
                float(c.get("T_edge_C", self.settings.T_edge_C)))

    def _settings(self, cond):
        return dataclasses.replace(self.settings, T_centre_C=cond[1], T_edge_C=cond[2])

    def _run(self, change, cond):
        p = {**NULL, **self.p0, **change}
        self.runs += 1
        out = run_forming(self._settings(cond), p, cond[0], self.comm, self.cache_dir)
        self.log(f"  forming run {self.runs}: {change or 'reference'} at {cond[0]:g} mm/s, T {cond[1]:g}/{cond[2]:g} C "
                 f"({float(out['wall_s']):.1f} s)")
        return out

    def _observe(self, runs):
        return np.concatenate([observe(runs[self.condition(o)], o, self.offset) for o in self.observations])

    def vector(self, theta, terms):
        v = {"mu": theta[0], "s_shear": theta[1]}
        for k, val in (terms or {}).items():
            v[TERM_PARAM[k]] = float(val[0])
        return np.array([v.get(n, self.p0.get(n, NULL[n])) - self.p0.get(n, NULL[n]) for n in self.names])

    def predict(self, theta, terms=None):
        return self.f0 + self.J @ self.vector(theta, terms)

    def full_model(self, theta, terms=None) -> np.ndarray:
        """The FE model itself (not linearised) at (theta, terms): checks the linearisation."""
        p = {"mu": float(theta[0]), "s_shear": float(theta[1])}
        for k, val in (terms or {}).items():
            p[TERM_PARAM[k]] = float(val[0])
        runs = {c: run_forming(self._settings(c), {**NULL, **p}, c[0], self.comm, self.cache_dir)
                for c in self.conditions}
        return self._observe(runs)
