"""The one builder from a validated case to a run: blank, tools, model, solver, stepping.

    case = load_case("demos/hemisphere.toml").updated({"mesh.element_size_mm": 20.0})
    sim = build_simulation(case)
    summary = sim.run()

``build_simulation`` composes the steps below; a caller that needs an engine object the case
file cannot express (a law whose parameters are ``fem.Constant`` s, re-used across runs without
recompiling) builds that step itself and passes it in (``blank=``, ``tools=``, ``materials=``)
while every other step stays the builder's.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from mpi4py import MPI

from drape_fenicsx.case.schema import Case


def stroke_end_time(case: Case) -> float:
    """Time (s) at which the stroke tool has travelled ``process.stroke_mm``."""
    m, stroke = case.tool(case.process.stroke_tool).motion, case.process.stroke_mm
    if m.travel_table is None:
        return m.start_s + stroke / m.speed_mm_s
    t, s = np.asarray(m.travel_table.x) + m.start_s, np.asarray(m.travel_table.y)  # start_s delays a table
    k = int(np.argmax(s >= stroke - 1e-12))
    if k == 0:
        return float(t[0])
    return float(t[k - 1] + (stroke - s[k - 1]) * (t[k] - t[k - 1]) / (s[k] - s[k - 1]))


def build_tools(case: Case) -> list:
    """The ``Tool`` of every ``[[tools]]`` entry."""
    return [spec.build(case.process.stroke_mm) for spec in case.tools]


def _is_simple_single_ply(case: Case) -> bool:
    p = case.plies
    return (len(p) == 1 and case.mesh.kind == "rectangle" and p[0].outline_mm is None
            and [a % 180 for a in p[0].fibre_angles_deg] == [0.0, 90.0])


def build_blank(case: Case, comm=MPI.COMM_WORLD, materials: dict | None = None):
    """The blank with its temperature field: one 0/90 ply on a rectangle gets the structured
    fibre-aligned mesh of ``rectangle_blank``, anything else a stack of fibre-aligned meshes.

    materials: built material objects that replace the case's, by material name.
    """
    from drape_fenicsx.case.temperature import apply
    from drape_fenicsx.solver import lu_package
    from drape_fenicsx.laminate import Laminate, Layer, stack_mesh
    from drape_fenicsx.meshes.blank import rectangle_blank
    from drape_fenicsx.ply import Ply

    given = materials or {}

    def material(name):
        return given[name] if name in given else case.materials[name].build(name)

    ms = case.mesh
    if _is_simple_single_ply(case):
        ps = case.plies[0]
        msh, facet_tags = rectangle_blank(comm, ms.size_x_mm, ms.size_y_mm, ms.element_size_mm, center=ms.center_mm)
        blank = Ply(msh, material(ps.material), ps.thickness_mm, ps.fibre_angles_deg, z0=ps.z_mm,
                    areal_weight_g_m2=ps.areal_weight_g_m2, name=ps.name, facet_tags=facet_tags)
    else:
        layers = [Layer(p.name, material(p.material), p.thickness_mm, tuple(p.fibre_angles_deg), p.areal_weight_g_m2,
                        None if p.outline_mm is None else np.asarray(p.outline_mm, float), meta={"stage": p.stage})
                  for p in case.plies]
        total = sum(layer.thickness for layer in layers)
        z_bottom = ms.stack_bottom_z_mm if ms.stack_bottom_z_mm is not None else -0.5 * total
        msh, cell_tags, facet_tags, reports = stack_mesh(comm, layers, ms.outline(), ms.element_size_mm)
        blank = Laminate(msh, cell_tags, layers, z_bottom=z_bottom, facet_tags=facet_tags, reports=reports)
    apply(case.temperature, blank, case.file, lu_solver=lu_package(solver_options(case)))  # before the forms are built: they capture the field
    return blank


def stage_activations(case: Case) -> list:
    """[(start time s, layer indices)] for sequential forming; empty for a single stage."""
    if len(case.process.stages) <= 1:
        return []
    return [(st.start_s, [i for i, p in enumerate(case.plies) if p.stage == k + 1])
            for k, st in enumerate(case.process.stages)]


def build_model(case: Case, blank, tools=None, extras=(), **options):
    """The ``FormingModel`` of the case on ``blank`` (``tools``: built tools instead of the case's;
    ``extras``: process add-ons, e.g. corner springs, ``drape_fenicsx.processes``; ``options``:
    keywords of ``FormingModel`` that replace the case's, as the explicit scheme needs)."""
    from drape_fenicsx.model import FormingModel

    s = case.solver
    kw = dict(gravity=case.process.gravity_mm_s2 if case.process.gravity else None,
              ply_ply_law=case.interfaces.build(), damping=s.damping_Ns_per_mm3,
              friction_regularisation=s.friction_regularisation_mm,
              friction_regularisation_rate=s.friction_regularisation_mm_s, penalty_factor=s.penalty_factor,
              friction_model=s.friction_model, mass_scaling=s.mass_scaling)
    kw.update(options)
    return FormingModel(blank, build_tools(case) if tools is None else tools, extras=extras, **kw)


def solver_options(case: Case) -> dict:
    """PETSc options of the case's Newton solves: ``[solver.petsc_options]`` over the LU
    package that ``[solver] reproducible`` selects."""
    from drape_fenicsx.solver import lu_options

    return lu_options(case.solver.reproducible, dict(case.solver.petsc_options))


def build_solver(case: Case, model):
    from drape_fenicsx.solver import FormingSolver

    s = case.solver
    return FormingSolver(model, solver_options(case), relaxed_residual=s.relaxed_residual_N,
                         relaxed_after=s.relaxed_after_iterations)


def build_control(case: Case):
    from drape_fenicsx.stepping import IncrementControl

    s = case.solver
    t_end = case.process.end_time_s or stroke_end_time(case)
    return IncrementControl(t_end, s.initial_increment_s, s.min_increment_s, s.max_increment_s)


def default_results_dir(case: Case) -> Path:
    """results/<name> next to the case file (the working directory for a case without a file)."""
    base = Path(case.file).resolve().parent if case.file else Path.cwd()
    return base / "results" / case.name


def build_simulation(case: Case, comm=MPI.COMM_WORLD, *, output_dir=None, write: bool = True, progress: bool = True,
                     resume: bool = False, per_ply: bool = True, blank=None, tools=None, materials=None, extras=()):
    """The run of ``case``: results in ``output_dir`` (default ``[output] directory`` or
    results/<name> next to the case file; ``write=False``: none), ``resume`` from its last checkpoint. ``blank``,
    ``tools``, ``materials``: built objects replacing those steps; ``extras``: process add-ons of
    the model (module docstring)."""
    from drape_fenicsx.checkpoint import case_digest
    from drape_fenicsx.simulation import Simulation

    if case.solver.scheme == "explicit":
        from drape_fenicsx.explicit.build import build_explicit_simulation

        return build_explicit_simulation(case, comm, output_dir=output_dir, write=write, progress=progress,
                                         resume=resume, per_ply=per_ply, blank=blank, tools=tools,
                                         materials=materials, extras=extras)
    if blank is None:
        blank = build_blank(case, comm, materials)
    model = build_model(case, blank, tools, extras)
    out = None
    if write:
        out = output_dir or case.output.directory or str(default_results_dir(case))
    return Simulation(model, build_solver(case, model), build_control(case), output_dir=out,
                      stroke_tool=case.process.stroke_tool, progress=progress, output_every=case.output.every,
                      png=case.output.png, vtx=case.output.vtx, case_file=case.file, title=case.name,
                      activations=stage_activations(case), per_ply=per_ply,
                      checkpoint_every=case.output.checkpoint_every, resume=resume, case_digest=case_digest(case),
                      force_limit_N=case.process.stroke_force_limit_N)


def run_case(case: Case, comm=MPI.COMM_WORLD, output_dir=None, progress=True, resume=False) -> dict:
    """Run a validated case; resume=True continues from the last complete checkpoint of its results."""
    sim = build_simulation(case, comm, output_dir=output_dir, progress=progress, resume=resume)
    summary = sim.run()
    summary["results_directory"] = str(sim.writer.dir) if sim.writer else None
    return summary


def run_case_file(path, comm=MPI.COMM_WORLD, output_dir=None, progress=True, resume=False) -> dict:
    """Run a case file (``run_case`` of ``load_case(path)``)."""
    from drape_fenicsx.case.loader import load_case

    return run_case(load_case(path), comm, output_dir, progress, resume)
