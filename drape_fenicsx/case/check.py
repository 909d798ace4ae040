"""``drape check``: a case validated as far as a run would, without running it.

Beyond the file (``load_case``), the check builds what a run builds before its first increment
-- the blank mesh, the tools, the model -- and refuses a tool surface that starts inside the
blank (the same test as ``Simulation.check_initial_state``), so a case that ``check`` passes does
not fail at the start of ``run``. It reports one verdict line with the element and DOF counts
and a rough run-time estimate (``estimate_wall_s``).
"""

from __future__ import annotations

import math

from mpi4py import MPI

# measured on the development machine (2 cores, README "Double dome"): the [0/90/0] double dome
# at 20 mm, 2 ranks, 35 increments in 23.4 s with REF_DOFS degrees of freedom; the series from
# 25 to 10 mm grew as DOFs^1.89 in wall time, about DOFs^1.4 per increment
REF_S_PER_INCREMENT = 23.4 / 35
REF_DOFS = 2457  # (3 plies x 819 nodes x 3)
PER_INCREMENT_EXPONENT = 1.4
# the explicit driver at 5 mm (README "Implicit or explicit"): EXPLICIT_REF_MS per step on 2 ranks
# with EXPLICIT_REF_DOFS, about linear in the DOFs per rank
EXPLICIT_REF_MS = 11.0
EXPLICIT_REF_DOFS = 37179


def estimate_increments(case) -> float:
    """Increments over the stroke if the steps grow to about half their maximum (rough)."""
    from drape_fenicsx.case.build import build_control

    c = build_control(case)
    s = case.solver
    return max(1.0, c.t_end / max(0.5 * s.max_increment_s, s.initial_increment_s))


def estimate_wall_s(dofs: int, increments: float, ranks: int) -> float:
    """A rough wall time (s) of the increments: per-increment cost scaled from the measured double
    dome by DOFs^1.4, shared by the ranks with a parallel efficiency of about 0.7. Within a factor
    of about 3 for cases like the demos; slower for hard contact, faster for gentle ones."""
    per = REF_S_PER_INCREMENT * (dofs / REF_DOFS) ** PER_INCREMENT_EXPONENT
    speedup = 1.0 + 0.7 * (ranks - 1)
    return per * increments * 2.0 / (1.0 + 0.7) / speedup  # (the reference ran on 2 ranks)


def _fmt_time(s: float) -> str:
    if s < 90:
        return f"{max(s, 1):.0f} s"
    if s < 5400:
        return f"{s / 60:.0f} min"
    return f"{s / 3600:.1f} h"


def estimate_explicit_wall_s(dofs: int, steps: float, ranks: int) -> float:
    """A rough wall time (s) of the explicit steps: the measured cost per step scaled by the DOFs
    per rank (the stable step shrinks as elements distort and tools close: a lower bound)."""
    per = 1e-3 * EXPLICIT_REF_MS * (dofs / EXPLICIT_REF_DOFS) * 2.0 / max(ranks, 1)
    return per * steps


def check_case(case, comm=MPI.COMM_WORLD) -> str:
    """Build the run of ``case`` (no results written) and check its start; the verdict line.
    ``CaseError`` on every rank for anything a run would refuse at its start."""
    from drape_fenicsx.case.build import build_simulation

    sim = build_simulation(case, comm, write=False, progress=False)
    sim.check_initial_state()
    m = sim.model
    msh = m.ply.V.mesh
    cells = msh.topology.index_map(msh.topology.dim).size_global
    nodes = m.ply.V.dofmap.index_map.size_global
    dofs = 3 * nodes
    tools = ", ".join(t.name for t in case.tools)
    where = case.file or "case"
    if case.solver.scheme == "explicit":
        steps = sim.control.t_end / sim.driver.dt_stable
        est = estimate_explicit_wall_s(dofs, steps, comm.size)
        work = (f"explicit, stable step {sim.driver.dt_stable:.3g} s at mass scaling "
                f"x{sim.driver.settings.mass_scaling:g}: about {math.ceil(steps)} steps")
    else:
        n_inc = estimate_increments(case)
        est = estimate_wall_s(dofs, n_inc, comm.size)
        work = f"about {math.ceil(n_inc)} increments"
    return (f"OK: {where} is valid: {len(case.plies)} ply(ies), tools {tools}; {cells} elements "
            f"({case.mesh.element_size_mm:g} mm), {nodes} nodes, {dofs} DOFs; {work}, roughly "
            f"{_fmt_time(est)} on {comm.size} rank(s) (an estimate within a factor of about 3)")
