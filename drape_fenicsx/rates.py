"""Slip rates of a run against the rates an interface law was fitted on (the wet-moulding paper Fig. 4b).

Rate-dependent laws (Cross viscosity, Hersey number, mu(T, v) tables) are fitted on a
test-bench range of slip rates - the wet-moulding paper: 100-700 mm/min; outside it they extrapolate.
The wet-moulding paper therefore compares the tangential velocities occurring during forming with the
parametrised range. ``SlipRateMonitor`` does this for every tool of a ``FormingModel``:
after each accepted increment it evaluates the nodal slip rate the law saw,

    v_slip = sqrt(|s|^2 + eps^2) / dt        (mm/s; ``ToolTerms.slip_rate`` of the model)

with s the tangential slip of the ply relative to the tool over the increment and dt the
physical time step, at the nodes in contact with that tool (g_eff <= 0, or g_eff below the
law's ``contact_range_mm`` for adhesive laws), and reports min / percentiles / max and the
fractions below and above ``law.fitted_rate_range``.

Note: sticking nodes show the regularisation floor eps/dt (the law is evaluated there too);
it is reported as ``rate_floor_mm_s``.

Usage::

    monitor = SlipRateMonitor(sim.model).attach(sim)   # samples after every accepted increment
    sim.run()
    print(monitor.format_report())
"""

from __future__ import annotations

import numpy as np
from dolfinx import fem
from mpi4py import MPI

PERCENTILES = (5, 25, 50, 75, 95)


class SlipRateMonitor:
    """Collect the nodal slip rates of every tool over a run (see the module docstring)."""

    def __init__(self, model, tools=None):
        self.model = model
        P1 = model.P1
        self._f = fem.Function(P1)
        self._n_owned = P1.dofmap.index_map.size_local
        pts = P1.element.interpolation_points
        jit = model.jit_options
        self.terms = [tt for tt in model.tool_terms if tools is None or tt.tool.name in tools]
        self._exprs = {tt.tool.name: (fem.Expression(tt.slip_rate, pts, jit_options=jit),
                                      fem.Expression(tt.gap_eff, pts, jit_options=jit)) for tt in self.terms}
        self.samples = {tt.tool.name: [] for tt in self.terms}
        self.steps = {tt.tool.name: [] for tt in self.terms}  # (time, mean, max) per increment
        self.floor = 0.0
        self._driver = None

    # ------------------------------------------------------------------ sampling
    def _nodal(self, expr) -> np.ndarray:
        self._f.interpolate(expr)
        return self._f.x.array[: self._n_owned].copy()

    def sample(self, driver=None):
        """Sample the rates of the last accepted increment (call after ``model.accept()``; as an
        ``on_accept`` observer it gets the driver, unused)."""
        m = self.model
        comm = m.comm
        self.floor = max(self.floor, m.friction_eps_mm() / float(m.dt.value))
        for tt in self.terms:
            name = tt.tool.name
            e_rate, e_gap = self._exprs[name]
            law = tt.law
            reach = float(getattr(law, "contact_range_mm", 0.0) or 0.0)
            gap = self._nodal(e_gap)
            mask = gap <= 0.0 if reach == 0.0 else gap < reach
            rate = self._nodal(e_rate)[mask]
            self.samples[name].append(rate)
            n = comm.allreduce(rate.size)
            mean = comm.allreduce(float(rate.sum())) / n if n else float("nan")
            vmax = comm.allreduce(float(rate.max(initial=-np.inf)), op=MPI.MAX)
            self.steps[name].append((m.time, mean, vmax if n else float("nan")))

    def attach(self, driver):
        """Sample after every accepted increment of ``driver`` (a ``Simulation`` or a rig with an
        ``on_accept`` observer list); returns self."""
        if self._driver is None:
            driver.on_accept.append(self.sample)
            self._driver = driver
        return self

    def detach(self):
        if self._driver is not None:
            self._driver.on_accept.remove(self.sample)
            self._driver = None

    # ------------------------------------------------------------------ report
    def report(self) -> dict:
        """Per tool: sample count, min, percentiles, max (mm/s) vs the law's fitted range."""
        comm = self.model.comm
        out = {}
        for tt in self.terms:
            name = tt.tool.name
            local = np.concatenate(self.samples[name]) if self.samples[name] else np.zeros(0)
            gathered = comm.allgather(local)
            rates = np.concatenate(gathered) if gathered else np.zeros(0)
            law = tt.law
            fitted = getattr(law, "fitted_rate_range", None)
            row = {"law": getattr(law, "name", type(law).__name__), "samples": int(rates.size),
                   "fitted_range_mm_s": tuple(fitted) if fitted is not None else None,
                   "rate_floor_mm_s": self.floor}
            if rates.size:
                row.update({"min_mm_s": float(rates.min()), "max_mm_s": float(rates.max()),
                            "mean_mm_s": float(rates.mean())})
                row.update({f"p{q:02d}_mm_s": float(v) for q, v in zip(PERCENTILES, np.percentile(rates, PERCENTILES))})
                if fitted is not None:
                    lo, hi = fitted
                    row["below_fraction"] = float(np.mean(rates < lo))
                    row["above_fraction"] = float(np.mean(rates > hi))
                    row["within_fraction"] = 1.0 - row["below_fraction"] - row["above_fraction"]
            out[name] = row
        return out

    def format_report(self) -> str:
        lines = ["slip rates in contact (mm/s) vs the fitted range of each interface law"]
        for name, r in self.report().items():
            if not r["samples"]:
                lines.append(f"  {name} ({r['law']}): no node in contact")
                continue
            s = (f"  {name} ({r['law']}): n={r['samples']} min {r['min_mm_s']:.3g}  p05 {r['p05_mm_s']:.3g}  "
                 f"median {r['p50_mm_s']:.3g}  p95 {r['p95_mm_s']:.3g}  max {r['max_mm_s']:.3g}")
            if r["fitted_range_mm_s"] is None:
                s += "  | fitted range unknown"
            else:
                lo, hi = r["fitted_range_mm_s"]
                s += (f"  | fitted {lo:.3g}-{hi:.3g}: {100 * r['within_fraction']:.0f} % within, "
                      f"{100 * r['below_fraction']:.0f} % below, {100 * r['above_fraction']:.0f} % above")
            lines.append(s)
        lines.append(f"  (sticking nodes sit at the regularisation floor eps/dt <= {self.floor:.3g} mm/s)")
        return "\n".join(lines)
