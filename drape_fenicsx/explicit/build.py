"""The explicit run of a validated case (``[solver] scheme = "explicit"``).

Called by ``drape_fenicsx.case.build.build_simulation``; blank, tools, stages and outputs are
built by the same steps as the implicit run, only the model options, the driver and the clock
differ.
"""

from __future__ import annotations

from pathlib import Path

from mpi4py import MPI

from drape_fenicsx.explicit.driver import ExplicitDriver, ExplicitSettings
from drape_fenicsx.explicit.equilibrium import ImplicitEquilibrium
from drape_fenicsx.explicit.simulation import ExplicitClock, ExplicitSimulation


def explicit_settings(case) -> ExplicitSettings:
    s, e = case.solver, case.solver.explicit
    ms = e.mass_scaling if e.mass_scaling is not None else (s.mass_scaling if s.mass_scaling > 0 else 1000.0)
    return ExplicitSettings(mass_scaling=ms, time_step_safety=e.time_step_safety,
                            contact_damping_ratio=e.contact_damping_ratio,
                            screening_margin_mm=e.screening_margin_mm, stable_step_every=e.stable_step_every)


def explicit_friction_rate(case) -> float:
    """The slip-rate friction regularisation (mm/s) of an explicit run: the case's, or the fixed
    width per increment over the initial increment (the rate it stood for)."""
    s = case.solver
    if s.friction_regularisation_mm_s is not None:
        return s.friction_regularisation_mm_s
    return s.friction_regularisation_mm / s.initial_increment_s


def build_explicit_simulation(case, comm=MPI.COMM_WORLD, *, output_dir=None, write=True, progress=True,
                              resume=False, per_ply=True, blank=None, tools=None, materials=None, extras=()):
    from drape_fenicsx.case.build import build_blank, build_model, solver_options, stage_activations, stroke_end_time
    from drape_fenicsx.checkpoint import case_digest

    if blank is None:
        blank = build_blank(case, comm, materials)
    # the driver integrates inertia itself (lumped mass) and needs no Newton predictor; friction
    # is regularised in slip rate, so that it does not depend on the (tiny) explicit step; the
    # pseudo-time springs serve the equilibrium check
    model = build_model(case, blank, tools, extras, mass_scaling=0.0, predictor=False, pseudo_time=True,
                        friction_regularisation_rate=explicit_friction_rate(case))
    s, e = case.solver, case.solver.explicit
    driver = ExplicitDriver(model, explicit_settings(case))
    t_end = case.process.end_time_s or stroke_end_time(case)
    clock = ExplicitClock(t_end, e.output_rows)
    eq = ImplicitEquilibrium(model, solver_options(case), dt=e.equilibrium_increment_s,
                             relaxed_residual=s.relaxed_residual_N,
                             pseudo_iterations=e.equilibrium_continuation_iterations)
    out = None
    if write:
        out = output_dir or case.output.directory or str(Path("results") / case.name)
    return ExplicitSimulation(model, driver, clock, equilibrium=eq, initial_equilibrium=e.initial_equilibrium,
                              final_equilibrium=e.equilibrium_check, output_dir=out,
                              stroke_tool=case.process.stroke_tool, progress=progress, output_every=case.output.every,
                              png=case.output.png, vtx=case.output.vtx, case_file=case.file, title=case.name,
                              activations=stage_activations(case), per_ply=per_ply,
                              checkpoint_every=case.output.checkpoint_every, resume=resume,
                              case_digest=case_digest(case), force_limit_N=case.process.stroke_force_limit_N)
