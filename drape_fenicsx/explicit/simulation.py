"""A forming run with the explicit driver: output rows, fields, checkpoints, trust checks.

The run is divided into output intervals (``ExplicitClock``): at the end of each the history
gets a row (the tool forces averaged over the interval: a box filter of the dynamic noise),
every ``[output] every`` rows the fields are written, every ``[output] checkpoint_every``
rows a checkpoint. The results folder, status files, per-ply outputs, report and checkpoints
are those of the implicit ``Simulation``.

Trust checks (``summary.json`` -> ``explicit``, and the history columns):

* kinetic / internal energy over the stroke (the largest ratio once the stored energy has
  reached 5 % of its final value; above 5 % the run warns);
* the work balance: external work = internal + kinetic + dissipated energy, relative error;
* the largest penetration / thickness;
* the punch force averaged over each interval, and its value at half stroke;
* with a stroke force limit (``[process] stroke_force_limit_N``), the stroke ends within the
  tenth of an interval in which the punch force, averaged over that tenth, reaches it;
* an implicit equilibrium check at the final state (``explicit/equilibrium.py``).

A step whose state is not finite (an instability) is not left to crash: the run returns to the
state of the last output row, halves the time-step safety factor and goes on; after
``max_retries`` such cut-backs it stops with a ``ConvergenceError``.
"""

from __future__ import annotations

import math

import numpy as np

from drape_fenicsx.errors import ConvergenceError
from drape_fenicsx.explicit.equilibrium import SHARE_KEY, TOP_NODES
from drape_fenicsx.simulation import Simulation
from drape_fenicsx.terms import State


class ExplicitClock:
    """Output intervals of an explicit run (the "increments" of its history and checkpoints)."""

    def __init__(self, t_end: float, rows: int, max_retries: int = 4):
        self.t_end = float(t_end)
        self.interval = self.t_end / max(int(rows), 1)
        self.total_cutbacks = 0
        self.max_retries = int(max_retries)

    def done(self, t: float) -> bool:
        return t >= self.t_end * (1 - 1e-12)

    def next_row_time(self, t: float) -> float:
        k = math.floor(t / self.interval + 1e-9) + 1
        return min(k * self.interval, self.t_end)

    def state(self) -> State:
        return State(scalars={"total_cutbacks": self.total_cutbacks})

    def restore(self, state: State):
        self.total_cutbacks = state.scalars["total_cutbacks"]


class ExplicitSimulation(Simulation):
    """``Simulation`` with the explicit ``driver`` (``ExplicitDriver``) instead of Newton."""

    def __init__(self, model, driver, clock: ExplicitClock, equilibrium=None, initial_equilibrium=True,
                 final_equilibrium=True, **kw):
        super().__init__(model, driver, clock, **kw)
        self.driver = driver
        self.equilibrium = equilibrium  # ImplicitEquilibrium or None
        self.initial_equilibrium = bool(initial_equilibrium) and equilibrium is not None
        self.final_equilibrium = bool(final_equilibrium) and equilibrium is not None
        self.equilibrium_report = None
        self.initial_report = None
        self._force_sums = np.zeros(len(model.tool_terms))
        self._steps_in_row = 0
        self._time_in_row = 0.0
        # the force limit is checked on the mean force of windows of 1/limit_windows_per_row of
        # an output row, so that the press stops within a tenth of a row of reaching it
        self.limit_windows_per_row = 10
        self._stroke_index = next((k for k, tt in enumerate(model.tool_terms) if tt.tool.name == self.stroke_tool),
                                  None)
        self._window = [0.0, 0.0]  # stroke-tool force x time, time (this rank's force)

    # ------------------------------------------------------------------ rows
    def record(self, its, dt):
        d, m = self.driver, self.model
        comm = self.comm
        T = max(self._time_in_row, 1e-300)
        sums = comm.allreduce(self._force_sums, op=_sum_op())
        row = {"time_s": m.time, "dt_s": self._time_in_row / max(self._steps_in_row, 1),
               "steps": self._steps_in_row, "stroke_mm": self.stroke()}
        for k, tt in enumerate(m.tool_terms):
            row[f"{tt.tool.name}_force_N"] = float(sums[k] / T)
            if tt.force_controlled:
                row[f"{tt.tool.name}_travel_mm"] = float(tt.s.value)
        row["max_shear_angle_deg"] = m.max_shear_angle_deg()
        eb = d.energy_balance()
        row["kinetic_energy_Nmm"] = eb["kinetic_energy_Nmm"]
        row["internal_energy_Nmm"] = eb["internal_energy_Nmm"]
        row["external_work_Nmm"] = eb["external_work_Nmm"]
        row["dissipated_Nmm"] = eb["dissipated_Nmm"]
        row["energy_balance_error"] = eb["balance_error"]
        row["stable_time_step_s"] = d.dt_stable
        self.history.append(row)
        if self.writer is not None:
            self.writer.add_row(row)
        self._force_sums[:] = 0.0
        self._steps_in_row = 0
        self._time_in_row = 0.0
        return row

    def state(self) -> State:
        st = super().state()
        st.scalars["row_sums"] = {"forces": self._force_sums.tolist(), "steps": self._steps_in_row,
                                  "time": self._time_in_row}
        return st

    def restore(self, state: State):
        super().restore(state)
        rs = state.scalars["row_sums"]
        self._force_sums[:] = rs["forces"]
        self._steps_in_row, self._time_in_row = rs["steps"], rs["time"]

    # ------------------------------------------------------------------ run
    def start(self):
        self.check_initial_state()
        if self.initial_equilibrium:  # settle under gravity and the holders, at rest
            self.initial_report = self.equilibrium.solve_at_rest(self.driver.time)
        self.driver.start()

    def current_time(self) -> float:
        return self.driver.time

    def end_of_stroke(self):
        if self.final_equilibrium:
            self.equilibrium_report = self.equilibrium.final_check(self)
            self.write_fields()

    def write_fields(self):
        if self.driver.forces.ply_contact is not None:  # the accumulated slip up to now
            self.driver.forces.ply_contact.sync_slip()
        super().write_fields()

    def write_checkpoint(self, wall0):
        self.driver.refresh()  # re-pair and re-screen here, as a resumed run does
        return super().write_checkpoint(wall0)

    def _loop(self, wall0, bar):
        """Explicit steps at the stable step, grouped into output rows (the increments)."""
        m, c, d = self.model, self.control, self.driver
        if not self.resume:
            self.write_fields()
        snapshot = d.snapshot()
        while not c.done(d.time):
            sig = self.stop_requested()  # a row boundary: the ranks agree on a signal
            if sig:
                self.interrupt(sig, wall0)
            t_row = c.next_row_time(d.time)
            limit_hit = None  # the window force that reached the stroke force limit
            while d.time < t_row * (1 - 1e-13):
                t_stage = next((a for a, _ in self.activations if a > d.time + 1e-12), None)
                t_stop = t_row if t_stage is None else min(t_row, t_stage)
                dt = min(d.dt_stable, t_stop - d.time)
                if t_stop - d.time - dt < 1e-9 * dt:
                    dt = t_stop - d.time
                d.step(dt)
                for k, tc in enumerate(d.forces.tools):
                    self._force_sums[k] += float(np.dot(tc.force_local, tc.direction)) * dt
                self._steps_in_row += 1
                self._time_in_row += dt
                window_force = self._window_force(dt, c.interval)
                if window_force is not None and window_force >= self.force_limit_N:
                    limit_hit = window_force
                    break  # the press stops: this row ends here
                if d.steps % 50 == 0 and not d.finite():
                    self._cut_back(snapshot)
                    t_row = c.next_row_time(d.time)
                    continue
                self._activate(d.time)
            if not d.finite():
                self._cut_back(snapshot)
                continue
            m.time = d.time
            self.increments += 1
            row = self.record(0, d.dt_prev)
            self.check_force_limit(row, force=limit_hit)
            self._window = [0.0, 0.0]
            for observer in self.on_accept:
                observer(self)
            if self.increments % self.output_every == 0 or c.done(d.time):
                self.write_fields()
            if (self.checkpoint_every and self.writer is not None and not c.done(d.time)
                    and self.increments % self.checkpoint_every == 0):
                self.write_checkpoint(wall0)
            snapshot = d.snapshot()
            if bar is not None:
                bar.update(min(c.interval, c.t_end - bar.n))
                bar.set_postfix_str(f"stroke {row['stroke_mm']:.1f} mm, {d.steps} steps, dt {d.dt_stable:.2g} s")
            elif self._plain_log:
                print(self.log_line(row), flush=True)

    def _window_force(self, dt: float, interval: float) -> float | None:
        """The stroke tool's mean force over the window that ends with this step, if a window
        ends here and the run has a force limit (collective then), else None."""
        if self.force_limit_N is None or self._stroke_index is None:
            return None
        tc = self.driver.forces.tools[self._stroke_index]
        self._window[0] += float(np.dot(tc.force_local, tc.direction)) * dt
        self._window[1] += dt
        if self._window[1] < interval / self.limit_windows_per_row * (1 - 1e-9):
            return None
        force = self.comm.allreduce(self._window[0], op=_sum_op()) / self._window[1]
        self._window = [0.0, 0.0]
        return force

    def log_line(self, row) -> str:
        forces = ", ".join(f"{k[:-8]} {row[k]:.4g} N" for k in row if k.endswith("_force_N"))
        return (f"row {self.increments}: t = {row['time_s']:.5g} s, stroke {row['stroke_mm']:.2f} mm, "
                f"{self.driver.steps} steps (dt {row['dt_s']:.3g} s), max shear {row['max_shear_angle_deg']:.1f} deg"
                + (f", {forces}" if forces else "") + f", KE/IE {_ratio(row):.3g}"
                + (f", {self.control.total_cutbacks} cut-backs" if self.control.total_cutbacks else ""))

    def _cut_back(self, snapshot):
        """An instability: back to the last row's state with half the safety factor."""
        d, c = self.driver, self.control
        c.total_cutbacks += 1
        if c.total_cutbacks > c.max_retries:
            raise ConvergenceError(
                f"the explicit integration became unstable at t = {d.time:.6g} s even with the time-step "
                f"safety factor cut to {d.settings.time_step_safety:.3g} ({self.increments} output rows kept). "
                "Check the mass scaling, the contact penalty and the tool set-up.")
        d.restore_snapshot(snapshot)
        self._window = [0.0, 0.0]
        d.settings.time_step_safety *= 0.5
        d.update_stable_step()
        self._force_sums[:] = 0.0
        self._steps_in_row = 0
        self._time_in_row = 0.0

    # ------------------------------------------------------------------ summary
    def trust_checks(self, summary: dict) -> list[str]:
        e = summary["explicit"]
        en = e["energy"]
        lines = [f"explicit central differences: {e['steps']} steps, mass scaling x{e['mass_scaling']:g}, "
                 f"stable step {_fmt(e['stable_time_step_s']['min'])} .. {_fmt(e['stable_time_step_s']['first'])} s",
                 f"kinetic / internal energy, largest over the stroke: {_fmt(e['kinetic_to_internal_max'])}"
                 + (" (ABOVE the 5 % limit of a quasi-static run)" if e["kinetic_to_internal_warning"] else
                    " (below the 5 % limit)") + _ke_ie_where(e.get("kinetic_to_internal")),
                 f"work balance, external = internal + kinetic + dissipated: relative error "
                 f"{_fmt(en.get('balance_error'))} (limit 2 %)",
                 f"largest tool penetration / ply thickness: {_fmt(summary.get('max_penetration_over_thickness'))}",
                 f"tool forces: {e['force_filter']}; punch force at half stroke "
                 f"{_fmt(e['punch_force_at_half_stroke_N'], '.4g')} N"]
        eq = e.get("equilibrium_check")
        if eq:
            if eq.get("converged"):
                lines.append(f"implicit equilibrium check at the final state: converged, residual "
                             f"{_fmt(eq.get('residual_before_N'))} -> {_fmt(eq.get('residual_after_N'))} N, max shear "
                             f"{_fmt(eq.get('max_shear_change_deg'), '+.3g')} deg, max draw-in "
                             f"{_fmt(eq.get('draw_in_max_change_mm'), '+.3g')} mm; the result: {eq.get('result')}")
            else:
                lines.append(f"implicit equilibrium check at the final state: NOT converged, residual "
                             f"{_fmt(eq.get('residual_before_N'))} N at the explicit state; the result: "
                             f"{eq.get('result')}" + _lowest_state_text(eq))
        return self.force_limit_line() + lines

    def summary(self, wall: float) -> dict:
        s = super().summary(wall)
        d = self.driver
        for key in ("newton_iterations", "relaxed_increments", "max_inertia_force_N", "inertia_to_punch_force_ratio"):
            s.pop(key, None)
        s["scheme"] = "explicit"
        s["increments"] = self.increments
        hist = self.history
        ie_final = hist[-1]["internal_energy_Nmm"] if hist else 0.0
        # the ratio once the stored energy is more than 5 % of its final value (before that it is
        # the kinetic energy of a blank carried along against almost nothing)
        rows = [(r["stroke_mm"], r["kinetic_energy_Nmm"] / r["internal_energy_Nmm"]) for r in hist
                if r["internal_energy_Nmm"] > 0.05 * ie_final and r["internal_energy_Nmm"] > 0]
        ke_ie, ke_ie_profile = None, None
        if rows:
            st, q = np.array(rows).T
            ke_ie = float(q.max())
            ds = np.diff(np.concatenate([[st[0]], st]))
            ke_ie_profile = {"at_stroke_mm": float(st[int(np.argmax(q))]), "final": float(q[-1]),
                             "from_stroke_mm": float(st[0]),
                             "stroke_share_above_5_percent": float(ds[q > 0.05].sum() / max(ds.sum(), 1e-12))}
        stroke_key = f"{self.stroke_tool}_force_N" if self.stroke_tool else None
        half = None
        if stroke_key and hist:
            strokes = np.array([r["stroke_mm"] for r in hist])
            half = float(np.interp(0.5 * strokes[-1], strokes, [r[stroke_key] for r in hist]))
        steps = max(d.steps, 1)
        s["explicit"] = {
            "steps": d.steps,
            "mass_scaling": d.settings.mass_scaling,
            "time_step_safety": d.settings.time_step_safety,
            "stable_time_step_s": {"first": d.dt_first, "min": d.dt_min, "last": d.dt_stable},
            "ms_per_step": {k: 1e3 * v / steps for k, v in d.timings.items()},
            "kinetic_to_internal_max": ke_ie,
            "kinetic_to_internal_warning": bool(ke_ie is not None and ke_ie > 0.05),
            "kinetic_to_internal": ke_ie_profile,
            "energy": d.energy_balance(),
            "punch_force_at_half_stroke_N": half,
            "force_filter": f"average over each output interval of {self.control.interval:.4g} s",
            "instability_cutbacks": self.control.total_cutbacks,
            "equilibrium_check": self.equilibrium_report,
            "initial_equilibrium": self.initial_report,
        }
        s["kinetic_to_internal_max"] = ke_ie
        s["equilibrium_residual_N"] = (None if self.equilibrium_report is None
                                       else self.equilibrium_report.get("residual_after_N"))
        return s


def _ke_ie_where(prof) -> str:
    if not prof:
        return ""
    return (f", at {prof['at_stroke_mm']:.3g} mm of stroke; {prof['final']:.3g} at the end; above 5 % over "
            f"{100 * prof['stroke_share_above_5_percent']:.0f} % of the stroke counted (from {prof['from_stroke_mm']:.3g} mm, "
            f"where the internal energy passes 5 % of its final value)")


def _lowest_state_text(eq) -> str:
    """What the lowest-residual state of a continuation that did not reach rest changes."""
    low = eq.get("lowest_residual_state")
    if eq.get("converged") or not low:
        return ""
    return (f"; the continuation's lowest residual {_fmt(low['residual_N'])} N, at a state that changes the max "
            f"shear by {_fmt(low.get('max_shear_change_deg'), '+.3g')} deg and the max draw-in by "
            f"{_fmt(low.get('draw_in_max_change_mm'), '+.3g')} mm (largest nodal move "
            f"{_fmt(low.get('max_displacement_change_mm'))} mm)" + _where_text(low.get("residual_where")))


def _where_text(where) -> str:
    if not where or where.get("at_reference_mm") is None:
        return ""
    X, share = where["at_reference_mm"], where.get(SHARE_KEY)
    return (f"; its largest nodal force {_fmt(where['largest_nodal_N'])} N on ply {where['ply']} at "
            f"({X[0]:.4g}, {X[1]:.4g}) mm of the flat blank, the {TOP_NODES} largest nodes carrying "
            f"{_fmt(None if share is None else 100 * share, '.3g')} % of |R|^2")


def _ratio(row) -> float:
    ie = row["internal_energy_Nmm"]
    return row["kinetic_energy_Nmm"] / ie if ie > 0 else float("nan")


def _fmt(v, spec=".3g"):
    return "n/a" if v is None else format(v, spec)


def _sum_op():
    from mpi4py import MPI

    return MPI.SUM
