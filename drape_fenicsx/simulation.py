"""Run a forming model over its stroke: adaptive increments, outputs, summary."""

from __future__ import annotations

import math
import sys
import time

import numpy as np
from mpi4py import MPI

from drape_fenicsx import faults
from drape_fenicsx.errors import ConvergenceError
from drape_fenicsx.output import ResultsWriter, git_commit, versions, wall_time_breakdown
from drape_fenicsx.stepping import IncrementControl


class DrawIn:
    """Draw-in of the blank outline (mm): how far each outline node lies inside the initial
    outline of its ply, in plan view (``postprocess.draw_in``, the package's one definition;
    summary.json, fields_nodes.bp, the per-ply files and the report all report this one).

    ``field`` (P1, ``draw_in_mm``; 0 inside the blank) on the space ``Q``, ``boundary`` the
    mask of the outline nodes over its local dofs.
    """

    def __init__(self, model):
        from drape_fenicsx.postprocess.layers import function, layers_of

        self.model = model
        self.field = function(model, "draw_in_mm", "P1")
        self.Q = self.field.function_space
        self.boundary = layers_of(model).boundary_node

    def update(self):
        from drape_fenicsx.postprocess.draw_in import measure_draw_in

        plies, _ = measure_draw_in(self.model)
        n = sum(p.n_nodes for p in plies)
        return {"max_mm": max(p.max_mm for p in plies),
                "mean_mm": sum(p.mean_mm * p.n_nodes for p in plies) / n if n else 0.0}


class Simulation:
    """Drive ``model`` with ``solver`` from t = 0 to ``control.t_end``.

    stroke_tool: name of the tool whose travel is the "stroke" (the punch).
    on_accept: callables ``f(simulation)`` run after every accepted increment, once it is
    recorded in ``history`` (monitors, e.g. ``rates.SlipRateMonitor``); append to the list.

    Interrupts: ``run`` holds SIGINT / SIGTERM (``faults.StopSignals``: they only set a flag)
    and asks ``stop_requested()`` at every increment boundary; when a rank got a signal,
    ``interrupt(signum, wall0)`` writes a checkpoint, marks the folder ``interrupted`` and raises
    ``faults.Interrupted`` on every rank. A subclass with a loop of its own (explicit
    dynamics) overrides ``_loop`` (and the hooks ``start``, ``current_time``, ``end_of_stroke``,
    ``log_line``) and asks ``if (sig := self.stop_requested()): self.interrupt(sig, wall0)`` at
    each of its own boundaries.
    """

    def __init__(self, model, solver, control: IncrementControl, output_dir=None, stroke_tool=None,
                 progress=True, output_every=1, png=True, vtx=True, case_file=None, title="forming",
                 activations=(), per_ply=True, checkpoint_every=0, resume=False, case_digest=None,
                 force_limit_N=None):
        self.model, self.solver, self.control = model, solver, control
        self.comm = model.comm
        self.stroke_tool = stroke_tool
        # a press with a force limit stops its stroke there (see ``check_force_limit``)
        self.force_limit_N = None if force_limit_N is None else float(force_limit_N)
        self.force_limit_stop = None
        if self.force_limit_N is not None and stroke_tool is None:
            raise ValueError("a stroke force limit needs the stroke tool")
        self.progress = progress and self.comm.rank == 0
        self._plain_log = False
        self.output_every = output_every
        self.png = png
        self.case_file = case_file
        self.title = title
        # sequential forming: [(time, layer indices)], each stage adds its plies at its time
        self.activations = sorted(activations, key=lambda a: a[0])
        self.per_ply = per_ply
        self.on_accept = []
        self._active = set()
        self.draw_in = DrawIn(model)
        self.increments = 0
        self.history = []
        # checkpoint / restart (drape_fenicsx/checkpoint.py)
        self.checkpoint_every = int(checkpoint_every or 0)
        self.resume = bool(resume)
        self.case_digest = case_digest
        self.resumed_from = None
        self.checkpoints_written = 0
        self._wall_before = 0.0  # wall time of the interrupted run(s) this one continues
        self.writer = None
        if self.resume:
            if output_dir is None:
                raise ValueError("resume needs the results directory of the interrupted run")
            from drape_fenicsx import checkpoint
            from drape_fenicsx.errors import CaseError

            def newest():
                return checkpoint.latest(output_dir, report=lambda m: print(f"drape: {m}", file=sys.stderr))
            self._resume_from = faults.on_rank0(self.comm, newest)  # (one reading, the same on every rank)
            if self._resume_from is None:
                raise CaseError(case_file, "--resume", f"no complete checkpoint in {output_dir}/checkpoints",
                                "a results folder of a run with [output] checkpoint_every > 0 that wrote one")
        if output_dir is not None:
            self.writer = ResultsWriter(output_dir, self.comm,
                                        [model.ply.u, model.contact_pressure, self.draw_in.field],
                                        [model.shear_angle_deg], write_vtx=vtx, resume=self.resume,
                                        before_moving=self._check_resume_case if self.resume else None)

    def _check_resume_case(self):
        from drape_fenicsx import checkpoint

        checkpoint.check_case(self._resume_from, self.case_digest, self.case_file)

    def _tool(self, name):
        return self.model.term(f"tool.{name}")

    def stroke(self) -> float:
        if self.stroke_tool is None:
            return self.model.time
        return float(self._tool(self.stroke_tool).s.value)

    def record(self, its, dt):
        m = self.model
        row = {"time_s": m.time, "dt_s": dt, "newton_iterations": its, "stroke_mm": self.stroke()}
        for tt in m.tool_terms:
            row[f"{tt.tool.name}_force_N"] = tt.press_force()
            if tt.force_controlled:
                row[f"{tt.tool.name}_travel_mm"] = float(tt.s.value)
        row["max_shear_angle_deg"] = m.max_shear_angle_deg()
        if m.damping_term is not None:
            row["damping_force_N"] = float(np.linalg.norm(m.damping_force()))
        if m.inertia_term is not None:
            row["inertia_force_N"] = float(np.linalg.norm(m.inertia_force()))
        self.history.append(row)
        if self.writer is not None:
            self.writer.add_row(row)
        return row

    def check_force_limit(self, row: dict, force: float | None = None) -> bool:
        """End the stroke here if the stroke tool's press force reached the limit: ``force``,
        or else the force of ``row`` (the same number on every rank).

        The press stops where it is, as a tonnage-limited press does: the run ends at this
        increment (the control's end time becomes now), and the summary and report say at
        which stroke and force."""
        if self.force_limit_N is None or self.force_limit_stop is not None:
            return False
        force = float(row[f"{self.stroke_tool}_force_N"] if force is None else force)
        if force < self.force_limit_N:
            return False
        self.force_limit_stop = {"limit_N": self.force_limit_N, "force_N": force, "stroke_mm": row["stroke_mm"],
                                 "time_s": row["time_s"], "planned_end_time_s": self.control.t_end}
        self.control.t_end = row["time_s"]
        return True

    def force_limit_line(self) -> list[str]:
        stop = self.force_limit_stop
        if stop is None:
            return [] if self.force_limit_N is None else [
                f"stroke force limit {self.force_limit_N:.4g} N: not reached (full stroke)"]
        return [f"STROKE STOPPED AT THE FORCE LIMIT: {self.stroke_tool} force {stop['force_N']:.4g} N >= "
                f"{stop['limit_N']:.4g} N at stroke {stop['stroke_mm']:.4g} mm (t = {stop['time_s']:.4g} s of "
                f"{stop['planned_end_time_s']:.4g} s planned)"]

    def write_fields(self):
        self.model.update_output_fields()
        self.draw_in.update()
        if self.writer is not None:
            self.writer.write_fields(self.model.time)
            if self.per_ply:
                from drape_fenicsx import postprocess as pp

                pp.write_ply_fields(self.model, self.writer.dir / "plies", self.model.time)

    def finish_outputs(self, summary=None):
        """Per-ply report, structural export and closing of the per-ply series (collective)."""
        if self.writer is None or not self.per_ply:
            return
        from drape_fenicsx import postprocess as pp

        pp.close_ply_fields(self.model)
        # written into a staging folder and moved into place when whole: a run killed while it
        # writes its report leaves only .finishing/, never a report that looks finished
        stage = self.writer.staging()
        rows = pp.ply_summary(self.model)  # once: the report's table and the run summary
        pp.write_report(self.model, stage, history=self.history, title=self.title, rows=rows,
                        trust=None if summary is None else self.trust_checks(summary), force_limit_N=self.force_limit_N)
        pp.export_structural(self.model, stage / "structural")
        self.writer.publish(stage)
        if summary is not None:
            summary["plies"] = rows

    def trust_checks(self, summary: dict) -> list[str]:
        """Lines for the report's "Trust checks" section, from the run summary."""
        lines = self.force_limit_line() + [
            f"implicit (Newton) increments: {summary.get('increments')}, Newton iterations "
            f"{summary.get('newton_iterations')}, relaxed increments {summary.get('relaxed_increments')}"]
        pen = summary.get("max_penetration_over_thickness")
        if pen is not None:
            lines.append(f"largest tool penetration / ply thickness: {pen:.3g}")
        ratio = summary.get("inertia_to_punch_force_ratio")
        if ratio is not None:
            lines.append(f"inertia force / punch force (mass scaling): {ratio:.3g}")
        return lines

    def state(self):
        """Counters, history rows and active stages of the run (for checkpoints)."""
        from drape_fenicsx.terms import State

        return State(scalars={"increments": self.increments, "history": self.history,
                              "active_layers": sorted(int(k) for k in self._active)})

    def restore(self, state):
        self.increments = state.scalars["increments"]
        self.history = list(state.scalars["history"])
        self._active = set(state.scalars["active_layers"])

    def resume_from_checkpoint(self):
        """Continue from the newest complete checkpoint (collective)."""
        from drape_fenicsx import checkpoint

        meta = checkpoint.read(self, self._resume_from, self.case_digest, self.case_file)
        self._wall_before = float(meta.get("wall_time_s", 0.0))
        self.resumed_from = {"checkpoint": str(self._resume_from), "increment": self.increments,
                             "time_s": self.model.time, "ranks_then": meta["ranks"]}
        if self.writer is not None:
            self.writer.set_rows(self.history)

    def write_checkpoint(self, wall0):
        from drape_fenicsx import checkpoint

        self.writer.check_space(extra_bytes=2 * self.writer.bytes_per_output)
        d = checkpoint.write(self, self.writer.dir, self._wall_before + time.perf_counter() - wall0,
                             self.case_digest)
        self.checkpoints_written += 1
        return d

    # ------------------------------------------------------------------ interrupts
    def stop_signals(self):
        """Context manager: SIGINT / SIGTERM set the stop flag (``faults.StopSignals``)."""
        return faults.StopSignals()

    def stop_requested(self) -> int:
        """The signal number (SIGINT / SIGTERM) a rank received, agreed by every rank; 0: go on.

        Collective (one all-reduce): call it at every increment boundary of every rank."""
        return faults.stop_requested(self.comm)

    def interrupt(self, signum: int, wall0: float):
        """Stop at this increment boundary (collective): checkpoint, status ``interrupted``,
        ``faults.Interrupted`` raised on every rank (exit code 128 + signum)."""
        import signal as _signal

        name = _signal.Signals(signum).name
        ckpt = None
        if self.writer is not None:
            ckpt = self.write_checkpoint(wall0)
            self.writer.interrupted(signum, self.model.time, ckpt, increments=self.increments)
        where = f"; checkpoint {ckpt}, continue with drape run CASE --resume" if ckpt is not None else ""
        raise faults.Interrupted(signum, f"{name} received: stopped at t = {self.model.time:.6g} s after "
                                         f"{self.increments} increments{where}")

    def run(self) -> dict:
        wall0 = time.perf_counter()
        m = self.model
        try:
            if self.resume:
                self.resume_from_checkpoint()
            else:
                self.start()
        except Exception as err:
            if self.writer is not None:
                self.writer.fail(str(err), m.time)
            raise
        bar = None
        self._plain_log = self.progress and not sys.stdout.isatty()  # one line per increment
        if self.progress and not self._plain_log:
            from tqdm import tqdm
            bar = tqdm(total=self.control.t_end, initial=m.time, unit="s", desc=self.title,
                       bar_format="{l_bar}{bar}| {n:.3g}/{total:.3g} s [{elapsed}<{remaining}] {postfix}")
        self._activate(m.time)
        try:
            with self.stop_signals():
                self._loop(wall0, bar)
        except (ConvergenceError, faults.Interrupted) as err:
            if bar is not None:
                bar.close()
            if isinstance(err, ConvergenceError) and self.writer is not None:
                self.write_fields()
                self.finish_outputs()  # the last converged state is still worth a report
                self.writer.fail(str(err), self.current_time(), increments=self.increments)
            raise
        except BaseException as err:  # not collective: the other ranks may not have raised
            if bar is not None:
                bar.close()
            if self.writer is not None:
                self.writer.fail(f"{type(err).__name__}: {err}", self.current_time(), collective=False,
                                 increments=self.increments)
            raise
        if bar is not None:
            bar.close()
        self.end_of_stroke()
        summary = self.summary(self._wall_before + time.perf_counter() - wall0)
        summary["wall_time_this_process_s"] = time.perf_counter() - wall0
        post0 = time.perf_counter()
        if self.writer is not None:
            if self.png:
                self.write_png()
            self.finish_outputs(summary)
        summary.update(wall_time_breakdown(wall0, post0))
        if self.writer is not None:
            self.writer.finish(summary)
        return summary

    # hooks of ``run`` that a scheme with a loop of its own (explicit dynamics) overrides
    def start(self):
        """Before the first increment of a fresh (not resumed) run."""
        self.check_initial_state()

    def current_time(self) -> float:
        return self.model.time

    def end_of_stroke(self):
        """After the last increment, before the summary and the outputs."""

    def _loop(self, wall0, bar):
        """The increments from the current time to the end of the stroke."""
        m, c = self.model, self.control
        self.write_fields()
        t = m.time
        while not c.done(t):
            sig = self.stop_requested()  # an increment boundary: the ranks agree on a signal
            if sig:
                self.interrupt(sig, wall0)
            dt = c.next_dt(t)
            t_next_stage = next((a for a, _ in self.activations if a > t + 1e-12), None)
            if t_next_stage is not None and t + dt > t_next_stage:
                dt = t_next_stage - t  # a stage starts exactly at an increment boundary
            m.set_increment(t + dt, dt)
            ok, its, reason = self.solver.solve()
            if not ok:
                m.reject()
                try:
                    c.failed(t, dt)
                except ConvergenceError as err:
                    cause = self.solver.last_domain_error
                    msg = f"{err} Last problem seen: {cause}" if cause else str(err)
                    msg += f" ({self.increments} increments converged"
                    msg += f"; results in {self.writer.dir})" if self.writer is not None else ")"
                    raise ConvergenceError(msg) from None
                continue
            m.accept()
            t = m.time
            self._activate(t)
            c.converged(its)
            self.increments += 1
            row = self.record(its, dt)
            self.check_force_limit(row)
            for observer in self.on_accept:
                observer(self)
            if self.increments % self.output_every == 0 or c.done(t):
                self.write_fields()
            if (self.checkpoint_every and self.writer is not None and not c.done(t)
                    and self.increments % self.checkpoint_every == 0):
                self.write_checkpoint(wall0)
            if bar is not None:
                bar.update(dt)
                bar.set_postfix_str(f"stroke {row['stroke_mm']:.1f} mm, Newton {its}")
            elif self._plain_log:
                print(self.log_line(row), flush=True)

    def log_line(self, row) -> str:
        """The plain progress line of an accepted increment (written when stdout is not a terminal)."""
        forces = ", ".join(f"{k[:-8]} {row[k]:.4g} N" for k in row if k.endswith("_force_N")
                           and not k.startswith(("damping", "inertia")))
        return (f"increment {self.increments}: t = {row['time_s']:.5g} s (dt {row['dt_s']:.3g} s), "
                f"stroke {row['stroke_mm']:.2f} mm, Newton {row['newton_iterations']}, "
                f"max shear {row['max_shear_angle_deg']:.1f} deg" + (f", {forces}" if forces else "")
                + (f", {self.control.total_cutbacks} cut-backs" if self.control.total_cutbacks else ""))

    def _activate(self, t):
        if not self.activations:
            return
        layers = set()
        for start, lay in self.activations:
            if start <= t + 1e-12:
                layers |= set(lay)
        if layers != self._active:
            self._active = layers
            self.model.set_active_layers(sorted(layers))

    def check_initial_state(self, tol_fraction=0.01):
        """Refuse to start with a tool already penetrating the blank."""
        from drape_fenicsx.errors import CaseError

        m = self.model
        for tt, gaps in zip(m.tool_terms, m.nodal_gaps()):
            g = self.comm.allreduce(gaps.min(initial=math.inf), op=MPI.MIN)
            if g < -tol_fraction * m.ply.thickness_max:
                raise CaseError(self.case_file, f"tools.{tt.tool.name}",
                                f"the tool penetrates the blank by {-g:.3g} mm at the start",
                                "initial gap >= 0 between tool surface and ply surface (mid-surface +- t/2)")

    def max_penetration_ratio(self) -> float:
        m = self.model
        worst = 0.0
        for gaps in m.nodal_gaps():
            g = self.comm.allreduce(gaps.min(initial=math.inf), op=MPI.MIN)
            worst = max(worst, -g / m.ply.thickness_max)
        return worst

    def summary(self, wall: float) -> dict:
        m = self.model
        di = self.draw_in.update()
        forces = {tt.tool.name: tt.press_force() for tt in m.tool_terms}
        peak = {}
        for tt in m.tool_terms:
            key = f"{tt.tool.name}_force_N"
            peak[tt.tool.name] = max((abs(r[key]) for r in self.history), default=0.0)
        damping = max((r.get("damping_force_N", 0.0) for r in self.history), default=0.0)
        inertia = max((r.get("inertia_force_N", 0.0) for r in self.history), default=0.0)
        main = peak.get(self.stroke_tool, 0.0) if self.stroke_tool else 0.0
        return {
            "case_file": self.case_file,
            "final_time_s": m.time,
            "stroke_mm": self.stroke(),
            "stroke_force_limit": None if self.force_limit_N is None else {
                "limit_N": self.force_limit_N, "reached": self.force_limit_stop is not None,
                **(self.force_limit_stop or {})},
            "max_shear_angle_deg": m.max_shear_angle_deg(),
            "draw_in_max_mm": di["max_mm"],
            "draw_in_mean_mm": di["mean_mm"],
            "final_tool_forces_N": forces,
            "peak_tool_forces_N": peak,
            "max_penetration_over_thickness": self.max_penetration_ratio(),
            "contact_penalty_N_mm3": {tt.tool.name: tt.k_n for tt in m.tool_terms},
            "max_damping_force_N": damping,
            "damping_to_punch_force_ratio": damping / main if main > 0 else None,
            "max_inertia_force_N": inertia,
            "inertia_to_punch_force_ratio": inertia / main if main > 0 else None,
            "increments": self.increments,
            "cutbacks": self.control.total_cutbacks,
            "newton_iterations": self.solver.total_iterations,
            "relaxed_increments": self.solver.relaxed_increments,
            "dofs": m.ply.V.dofmap.index_map.size_global * 3,
            "ranks": self.comm.size,
            "wall_time_s": wall,
            "resumed_from": self.resumed_from,
            "checkpoints_written": self.checkpoints_written,
            "case_digest": self.case_digest,
            "finished_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "timings_s": dict(self.solver.timings),
            "versions": versions(),
            "git_commit": git_commit(),
        }

    def write_png(self):
        """shear_angle.png: the shear angle of every ply, one panel each (``postprocess.render``)."""
        if self.per_ply:
            return  # the report draws shear_angle.png with its other figures
        import os

        from drape_fenicsx.postprocess.gather import cell_values, gather_stack
        from drape_fenicsx.postprocess.render import colour_range, render_plies

        m = self.model
        m.update_output_fields()
        stack = gather_stack(m, {"shear_angle_deg": cell_values(m.shear_angle_deg)})
        if stack is not None:
            tmp = self.writer.dir / "shear_angle.tmp.png"  # renamed when complete
            plies = stack.plies()
            render_plies(tmp, plies, "shear_angle_deg", "shear angle [deg]", cmap="coolwarm",
                         clim=colour_range([p.cell_data["shear_angle_deg"] for p in plies], symmetric=True),
                         title=f"{self.title}: shear angle at stroke {self.stroke():.1f} mm")
            os.replace(tmp, self.writer.dir / "shear_angle.png")
