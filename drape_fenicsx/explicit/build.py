"""Build an explicit run (``ExplicitSimulation``) from a validated case."""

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


def build_explicit_simulation(case, materials, comm=MPI.COMM_WORLD, case_file=None, output_dir=None,
                              progress=True, resume=False):
    from drape_fenicsx.case_interfaces import apply_temperature, build_interface
    from drape_fenicsx.checkpoint import case_digest
    from drape_fenicsx.model import FormingModel
    from drape_fenicsx.runner import (build_blank, build_tools, explicit_friction_rate, model_options,
                                      stage_activations, stroke_end_time)

    ply = build_blank(case, materials, comm)
    apply_temperature(ply, case.temperature, case_file)
    s, e = case.solver, case.solver.explicit
    opts = model_options(s)
    opts.update(mass_scaling=0.0, friction_regularisation_rate=explicit_friction_rate(s), predictor=False)
    model = FormingModel(ply, build_tools(case), gravity=case.process.gravity_mm_s2 if case.process.gravity else None,
                         ply_ply_friction=case.interfaces.ply_ply_friction,
                         ply_ply_law=build_interface(case.interfaces.ply_ply), **opts)
    driver = ExplicitDriver(model, explicit_settings(case))
    t_end = case.process.end_time_s or stroke_end_time(case)
    clock = ExplicitClock(t_end, e.output_rows)
    eq = ImplicitEquilibrium(model, s.petsc_options, dt=e.equilibrium_increment_s,
                             relaxed_residual=s.relaxed_residual_N)
    out = output_dir or case.output.directory or str(Path("results") / case.name)
    return ExplicitSimulation(model, driver, clock, equilibrium=eq, initial_equilibrium=e.initial_equilibrium,
                              final_equilibrium=e.equilibrium_check, output_dir=out,
                              stroke_tool=case.process.stroke_tool, progress=progress, output_every=case.output.every,
                              png=case.output.png, vtx=case.output.vtx, case_file=case_file, title=case.name,
                              activations=stage_activations(case), checkpoint_every=case.output.checkpoint_every,
                              resume=resume, case_digest=case_digest(case))
