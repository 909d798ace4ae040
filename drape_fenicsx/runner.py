"""Build a run from a validated case and execute it (used by the CLI and the demos)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from mpi4py import MPI

from drape_fenicsx.case import Case, load_case
from drape_fenicsx.case_interfaces import apply_temperature, build_interface
from drape_fenicsx.tables import Table1D
from drape_fenicsx.tools import Tool, constant_speed_travel, shape_from_dict


def stroke_end_time(case: Case) -> float:
    """Time (s) at which the stroke tool has travelled ``process.stroke_mm``."""
    st = next(t for t in case.tools if t.name == case.process.stroke_tool)
    m, stroke = st.motion, case.process.stroke_mm
    if m.travel_table is None:
        return m.start_s + stroke / m.speed_mm_s
    t, s = np.asarray(m.travel_table.x) + m.start_s, np.asarray(m.travel_table.y)  # start_s delays a table
    k = int(np.argmax(s >= stroke - 1e-12))
    if k == 0:
        return float(t[0])
    return float(t[k - 1] + (stroke - s[k - 1]) * (t[k] - t[k - 1]) / (s[k] - s[k - 1]))


def build_tools(case: Case) -> list[Tool]:
    tools = []
    for spec in case.tools:
        m = spec.motion
        travel = force = None
        if m.control == "displacement":
            if m.travel_table is not None and m.travel_table.y[0] == 0.0:
                # a stamp profile (drape_fenicsx.processes.stamps): delayed by start_s, held at its end
                from drape_fenicsx.processes.stamps import stamp_travel_table

                travel = stamp_travel_table(m.travel_table.x, m.travel_table.y, m.start_s)
            elif m.travel_table is not None:
                travel = m.travel_table.build()
            else:
                travel = constant_speed_travel(m.speed_mm_s, m.start_s, m.travel_mm or case.process.stroke_mm)
        elif m.control == "force":
            force = m.force_table.build() if m.force_table is not None else Table1D((0.0, 1e12), (m.force_N, m.force_N))
        tools.append(Tool(spec.name, shape_from_dict(spec.shape), tuple(m.direction), m.control, travel, force,
                          friction=spec.friction, penalty=spec.penalty_N_mm3, max_travel=m.max_travel_mm,
                          interface=build_interface(spec.interface),  # None: Coulomb(friction)
                          layers=None if spec.layers is None else tuple(spec.layers)))
    return tools


def _is_simple_single_ply(case: Case) -> bool:
    p = case.plies
    return (len(p) == 1 and case.mesh.kind == "rectangle" and p[0].outline_mm is None
            and [a % 180 for a in p[0].fibre_angles_deg] == [0.0, 90.0])


def build_blank(case: Case, materials: dict, comm):
    """A ``Ply`` (one 0/90 ply on a rectangle) or a ``Laminate`` (anything else)."""
    from drape_fenicsx.laminate import Laminate, Layer, stack_mesh
    from drape_fenicsx.meshes.blank import rectangle_blank
    from drape_fenicsx.ply import Ply

    ms = case.mesh
    if _is_simple_single_ply(case):
        ps = case.plies[0]
        msh, facet_tags = rectangle_blank(comm, ms.size_x_mm, ms.size_y_mm, ms.element_size_mm, center=ms.center_mm)
        return Ply(msh, materials[ps.material].build(ps.material), ps.thickness_mm, ps.fibre_angles_deg,
                   z0=ps.z_mm, areal_weight_g_m2=ps.areal_weight_g_m2, name=ps.name, facet_tags=facet_tags)
    layers = [Layer(p.name, materials[p.material].build(p.material), p.thickness_mm, tuple(p.fibre_angles_deg),
                    p.areal_weight_g_m2, None if p.outline_mm is None else np.asarray(p.outline_mm, float),
                    meta={"stage": p.stage}) for p in case.plies]
    total = sum(layer.thickness for layer in layers)
    z_bottom = ms.stack_bottom_z_mm if ms.stack_bottom_z_mm is not None else -0.5 * total
    msh, cell_tags, facet_tags, reports = stack_mesh(comm, layers, ms.outline(), ms.element_size_mm)
    return Laminate(msh, cell_tags, layers, z_bottom=z_bottom, facet_tags=facet_tags, reports=reports)


def stage_activations(case: Case) -> list:
    """[(start time s, layer indices)] for sequential forming; empty for a single stage."""
    if len(case.process.stages) <= 1:
        return []
    return [(st.start_s, [i for i, p in enumerate(case.plies) if p.stage == k + 1])
            for k, st in enumerate(case.process.stages)]


def model_options(s) -> dict:
    """``FormingModel`` keyword arguments from a case's ``[solver]`` table (``SolverSpec``)."""
    return dict(damping=s.damping_Ns_per_mm3, friction_regularisation=s.friction_regularisation_mm,
                friction_regularisation_rate=s.friction_regularisation_mm_s, penalty_factor=s.penalty_factor,
                friction_model=s.friction_model, mass_scaling=s.mass_scaling)


def explicit_friction_rate(s) -> float:
    """The slip-rate friction regularisation (mm/s) an explicit run uses: the case's, or the fixed
    width per increment over the initial increment (the rate it stood for)."""
    if s.friction_regularisation_mm_s is not None:
        return s.friction_regularisation_mm_s
    return s.friction_regularisation_mm / s.initial_increment_s


def build_simulation(case: Case, materials: dict, comm=MPI.COMM_WORLD, case_file=None, output_dir=None,
                     progress=True, resume=False):
    if case.solver.scheme == "explicit":
        from drape_fenicsx.explicit.build import build_explicit_simulation

        return build_explicit_simulation(case, materials, comm, case_file=case_file, output_dir=output_dir,
                                         progress=progress, resume=resume)
    from drape_fenicsx.model import FormingModel
    from drape_fenicsx.simulation import Simulation
    from drape_fenicsx.solver import FormingSolver
    from drape_fenicsx.checkpoint import case_digest
    from drape_fenicsx.stepping import IncrementControl

    ply = build_blank(case, materials, comm)
    apply_temperature(ply, case.temperature, case_file)  # [temperature] (issue 4); before the forms are built
    s = case.solver
    model = FormingModel(ply, build_tools(case),
                         gravity=case.process.gravity_mm_s2 if case.process.gravity else None,
                         ply_ply_friction=case.interfaces.ply_ply_friction,
                         ply_ply_law=build_interface(case.interfaces.ply_ply), **model_options(s))
    solver = FormingSolver(model, {k: v for k, v in s.petsc_options.items()}, relaxed_residual=s.relaxed_residual_N,
                           relaxed_after=s.relaxed_after_iterations)
    t_end = case.process.end_time_s or stroke_end_time(case)
    control = IncrementControl(t_end, s.initial_increment_s, s.min_increment_s, s.max_increment_s)
    out = output_dir or case.output.directory or str(Path("results") / case.name)
    return Simulation(model, solver, control, output_dir=out, stroke_tool=case.process.stroke_tool,
                      progress=progress, output_every=case.output.every, png=case.output.png,
                      vtx=case.output.vtx, case_file=case_file, title=case.name,
                      activations=stage_activations(case), checkpoint_every=case.output.checkpoint_every,
                      resume=resume, case_digest=case_digest(case))


def run_case_file(path, comm=MPI.COMM_WORLD, output_dir=None, progress=True, resume=False) -> dict:
    """Run a case file; resume=True continues from the last complete checkpoint of its results."""
    case, materials = load_case(path)
    sim = build_simulation(case, materials, comm, case_file=str(path), output_dir=output_dir, progress=progress,
                           resume=resume)
    summary = sim.run()
    summary["results_directory"] = str(sim.writer.dir) if sim.writer else None
    return summary
