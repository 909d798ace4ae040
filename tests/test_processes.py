"""Forming processes: segmented stamps, diaphragm / vacuum forming, wrinkle control.

Analytic checks first (nodal springs and forces against their closed forms and the
membrane reaction, frame rotation exact at the edge, vacuum resultant = p x frame area,
stamp positions against their profiles), then small forming runs that must complete.
"""

import math

import numpy as np
import pytest
from mpi4py import MPI

from conftest import solve_steps
from drape_fenicsx.materials import FibreTension, ShearLaw, WovenFabric
from drape_fenicsx.meshes.blank import structured_rectangle
from drape_fenicsx.model import DirichletCondition, FormingModel
from drape_fenicsx.ply import Ply
from drape_fenicsx.processes import wrinkle_control as wc
from drape_fenicsx.solver import FormingSolver

T = 0.5


def _strip(comm=MPI.COMM_WORLD, lx=40.0, ly=10.0, nx=8, ny=2):
    msh, tags = structured_rectangle(comm, lx, ly, nx, ny)
    mat = WovenFabric((FibreTension(1000.0), FibreTension(1000.0)), ShearLaw((0.05,)))
    return Ply(msh, mat, T, (0.0, 90.0), facet_tags=tags)


def _clamp_left(lx=40.0):
    return DirichletCondition(lambda x: np.isclose(x[0], -lx / 2), (0, 1, 2), name="clamp")


def test_corner_spring_force_is_k_stretch_plus_pretension_and_balanced_by_the_membrane():
    """Springs on the right-edge corners of a clamped strip: spring force = k (l - l0) + T0 at
    the solved length, equal to the clamp reaction of the stretched strip (1e-8)."""
    ply = _strip()
    corners = [(20.0, -5.0), (20.0, 5.0)]
    k, l0, T0, anchor_dist = 50.0, 30.0, 2.0, 31.0  # springs initially stretched by 1 mm
    springs = wc.corner_springs(ply, corners, k, free_length=l0, pretension=T0, directions=[(1, 0, 0)] * 2)
    springs.anchors[:] = ply.reference_points()[springs.nodes] + np.array([anchor_dist, 0.0, 0.0])
    model = FormingModel(ply, [], dirichlet=[_clamp_left()], damping=1e-8, extras=[springs])
    solver = FormingSolver(model)
    solve_steps(model, solver, [1.0])
    length, tension = springs.spring_state(model)
    comm = MPI.COMM_WORLD
    n_owned = ply.V.dofmap.index_map.size_local
    own = springs.nodes < n_owned
    assert comm.allreduce(int(own.sum())) == 2  # one node per corner
    x = ply.reference_points()[springs.nodes] + ply.u.x.array.reshape(-1, 3)[springs.nodes]
    r = springs.anchors - x
    assert np.allclose(np.linalg.norm(r, axis=1), length)
    assert np.allclose(tension, k * (length - l0) + T0)
    # force on the blank: tension along the unit vector towards the anchor
    expected = np.array(comm.allreduce((tension[own, None] * r[own] / length[own, None]).sum(axis=0)))
    total = springs.total_force(model)
    assert total == pytest.approx(expected, rel=1e-10, abs=1e-10)
    # ... balanced by the stretched strip: the clamp reaction
    assert -solver.reaction(0) == pytest.approx(expected, rel=1e-8, abs=1e-8)
    # the strip gives way: the springs relax from their initial 1 mm stretch, not fully
    stretch = comm.allreduce(float((length[own] - l0).sum())) / 2
    assert 0.0 < stretch < 1.0
    assert expected[0] == pytest.approx(2 * (k * stretch + T0), rel=1e-6)


def test_corner_forces_are_balanced_by_the_clamp_reaction():
    ply = _strip()
    forces = wc.corner_forces(ply, [(20.0, -5.0), (20.0, 5.0)], 3.0, directions=[(1, 0, 0), (1, 0, 0)])
    model = FormingModel(ply, [], dirichlet=[_clamp_left()], damping=1e-8, extras=[forces])
    solver = FormingSolver(model)
    solve_steps(model, solver, [1.0])
    assert forces.total_force(model) == pytest.approx([6.0, 0.0, 0.0], abs=1e-10)
    assert solver.reaction(0) == pytest.approx([-6.0, 0.0, 0.0], abs=1e-6)  # Newton tolerance + damping


# ----------------------------------------------------------------------------- diaphragm
def _rubber_sheet(comm=MPI.COMM_WORLD, size=40.0, n=8, t=1.0):
    from drape_fenicsx.materials_rubber import NeoHookeanMembrane

    msh, tags = structured_rectangle(comm, size, size, n, n)
    return Ply(msh, NeoHookeanMembrane(0.335, t), t, (0.0, 90.0), facet_tags=tags)


def test_frame_rotation_moves_the_edge_exactly_and_vacuum_resultant_is_p_times_frame_area():
    """A rubber sheet in a frame rotating 10 deg about its hinge (x = -20, axis y) under a
    vacuum ramp: the frame nodes sit on the exact rigid rotation, the pressure resultant is
    p A n(theta) (an exact identity for a rim in a plane: sum of the triangle vector areas),
    and the frame reaction balances it (minus the small nodal damping)."""
    from drape_fenicsx.processes import diaphragm as dia
    from drape_fenicsx.tables import Table1D

    sheet = _rubber_sheet()
    rot = dia.FrameRotation((-20.0, 0.0, 0.0), (0.0, 1.0, 0.0), Table1D((0.0, 1.0), (0.0, 10.0)))
    vac = dia.LayerPressure(Table1D((0.0, 1.0), (0.0, 2e-3)))
    frame = dia.frame_condition(sheet, 0, rot)
    model = FormingModel(sheet, [], dirichlet=[frame], damping=1e-5, extras=[vac])
    solver = FormingSolver(model)
    A = 40.0 * 40.0
    for t in (0.2, 0.4, 0.6, 0.8, 1.0):
        solve_steps(model, solver, [t])
        X = sheet.reference_points()[frame.nodes]
        x = X + sheet.u.x.array.reshape(-1, 3)[frame.nodes]
        assert np.abs(x - rot.positions(t, X)).max() < 1e-12
        theta = math.radians(10.0 * t)
        n = np.array([math.sin(theta), 0.0, math.cos(theta)])  # R_y(theta) e_z
        p = 2e-3 * t
        assert vac.total_force(model) == pytest.approx(-p * A * n, abs=1e-9 * p * A)
        reaction = solver.reaction(0) - model.damping_force()
        assert reaction == pytest.approx(p * A * n, abs=1e-5 * p * A)
    # the sheet bulges away from the vacuum side, centre below the rotated frame plane
    c = np.flatnonzero(np.hypot(*sheet.reference_points()[:, :2].T) < 1e-9)
    if c.size:
        xc = sheet.reference_points()[c[0]] + sheet.u.x.array.reshape(-1, 3)[c[0]]
        assert np.dot(xc - rot.positions(1.0, np.zeros((1, 3)))[0], n) < -1.0


# ----------------------------------------------------------------------------- segmented stamps
def _stamps(T_ply=T, gap=0.5):
    from drape_fenicsx.processes.stamps import stamp
    from drape_fenicsx.tools import Cylinder, RoundedBox

    top = T_ply / 2 + gap  # underside of the stamps at the start
    press = gap + 0.002  # holders close the gap and compress the ply by 2 um
    slant = np.array([-0.2, 0.0, -1.0])
    s1 = stamp("S1", RoundedBox((-25.0, 0.0, top + 2.0), (5.0, 15.0, 2.0), 0.5), (0, 0, -1),
               (0.0, 0.2), (0.0, press), start_s=0.0, friction=0.1)
    s2 = stamp("S2", RoundedBox((25.0, 0.0, top + 2.0), (5.0, 15.0, 2.0), 0.5), slant,
               (0.0, 0.2), (0.0, press * np.linalg.norm(slant)), start_s=0.05, friction=0.1)
    r = 10.0 - T_ply - 0.05
    s3 = stamp("S3", Cylinder((0.0, 0.0, top + r), (0.0, 1.0, 0.0), r), (0, 0, -1),
               (0.0, 0.3, 0.6), (0.0, 2.0, T_ply + gap + r - 4.0), start_s=0.25,  # concentric with the groove
               friction=0.1)
    return [s1, s2, s3]


def test_stamps_move_in_the_given_order_with_their_profiles():
    from drape_fenicsx.processes.stamps import start_order, stamp_positions, stamp_travel_table

    s1, s2, s3 = _stamps()
    assert start_order([s3, s2, s1]) == ["S1", "S2", "S3"]
    tab = stamp_travel_table((0.0, 0.3, 0.6), (0.0, 2.0, 5.0), start_s=0.25)
    assert tab(0.0) == 0.0 and tab(0.25) == 0.0 and tab(0.4) == pytest.approx(1.0)
    assert tab(0.85) == pytest.approx(5.0) and tab(100.0) == pytest.approx(5.0)  # held, not extrapolated
    pos = stamp_positions([s2], [0.0, 0.05, 0.15, 0.25, 1.0])["S2"]
    d = np.array([-0.2, 0.0, -1.0]) / math.hypot(0.2, 1.0)
    assert np.allclose(pos[:2], 0.0)
    assert np.allclose(np.cross(pos[2:], d), 0.0)  # along its own slanted direction
    assert pos[3, 2] == pytest.approx(-0.502) and pos[4, 2] == pytest.approx(-0.502)
    with pytest.raises(ValueError):
        stamp_travel_table((0.0, 0.1), (1.0, 2.0))  # a profile starts at 0 mm


def test_three_stamp_sequence_forms_a_ply_into_a_groove():
    """Holder stamps S1 (vertical) and S2 (slanted, 0.05 s later), then the groove stamp S3
    with a two-rate profile: every increment the model's stamp offsets are the profiles, the
    run completes and the ply ends in the groove."""
    from drape_fenicsx.simulation import Simulation
    from drape_fenicsx.stepping import IncrementControl
    from drape_fenicsx.tools import Cylinder, Difference, Plane, Tool

    msh, tags = structured_rectangle(MPI.COMM_WORLD, 60.0, 20.0, 24, 8)
    mat = WovenFabric((FibreTension(1000.0), FibreTension(1000.0)), ShearLaw((0.05,)))
    ply = Ply(msh, mat, T, (0.0, 90.0), facet_tags=tags)
    groove = Difference(Plane((0.0, 0.0, -T / 2), (0.0, 0.0, 1.0)),
                        Cylinder((0.0, 0.0, -T / 2 + 4.0), (0.0, 1.0, 0.0), 10.0))
    stamps = _stamps()
    die = Tool("die", groove, friction=0.1)
    model = FormingModel(ply, [die] + stamps, damping=1e-6)
    sim = Simulation(model, FormingSolver(model), IncrementControl(0.85, 0.05, 1e-4, 0.05), progress=False)
    seen = []
    accept = model.accept

    def recording_accept():
        accept()
        seen.append((model.time, [float(tt.s.value) for tt in model.tool_terms[1:]]))

    model.accept = recording_accept
    summary = sim.run()
    assert summary["final_time_s"] == pytest.approx(0.85)
    assert len(seen) >= 17
    for t, s in seen:
        assert s == pytest.approx([st.travel(t) for st in stamps], abs=1e-12)
    # order: S1 moves first, S2 from 0.05 s, S3 from 0.25 s
    first_move = [min((t for t, s in seen if abs(s[i]) > 0), default=None) for i in range(3)]
    assert first_move[0] < first_move[1] < first_move[2]
    assert first_move[1] > 0.05 - 1e-9 and first_move[2] > 0.25 - 1e-9
    assert summary["max_penetration_over_thickness"] < 0.1
    # the ply reached the bottom of the groove (z = -6 + T/2 for the mid-surface)
    zmin = MPI.COMM_WORLD.allreduce(float(ply.u.x.array.reshape(-1, 3)[:, 2].min()), op=MPI.MIN)
    assert zmin == pytest.approx(-6.0 + 0.0, abs=0.3)


def test_small_diaphragm_run_conforms_the_ply_to_the_tool():
    """A UD ply stuck (tack) under a neo-Hookean diaphragm pre-stretched 5 % in an 80 x 80 mm
    frame tilted 4 deg: the frame turns down onto the table (0.5 s), then the membrane-preforming report Fig. 7
    vacuum ramp (scaled to 0.01 MPa) presses membrane and ply onto a spherical mould (R 60)."""
    from drape_fenicsx.laminate import Layer
    from drape_fenicsx.materials_rubber import NeoHookeanMembrane
    from drape_fenicsx.materials_ud import UDPrepreg
    from drape_fenicsx.meshes.fibre_aligned import rectangle_outline
    from drape_fenicsx.processes import diaphragm as dia
    from drape_fenicsx.simulation import Simulation
    from drape_fenicsx.stepping import IncrementControl
    from drape_fenicsx.tools import Plane, Sphere, Tool

    plies = [Layer("ud0", UDPrepreg(), 0.25, (0.0,), outline=rectangle_outline(40.0, 40.0, (0.0, 0.0)))]
    tools = [Tool("mould", Sphere((0.0, 0.0, -60.0), 60.0), friction=0.3),
             Tool("table", Plane((0.0, 0.0, -8.0), (0.0, 0.0, 1.0)), friction=0.3)]
    model, info = dia.build_diaphragm_model(MPI.COMM_WORLD, plies, NeoHookeanMembrane(0.335, 1.0), 1.0, (80.0, 80.0),
                                            8.0, tools, tilt_deg=4.0, vacuum=dia.vacuum_table(0.5, 0.5, 0.01))
    sim = Simulation(model, FormingSolver(model), IncrementControl(1.0, 0.05, 1e-4, 0.05), progress=False)
    summary = sim.run()
    assert summary["final_time_s"] == pytest.approx(1.0)
    c = dia.conformity(model, 0, [0], 0.05)
    assert c["fraction_in_contact"] > 0.9, c
    assert c["max_gap_mm"] < 0.3, c
    # the frame is down on the table plane of the hinge, the membrane pre-stretched in it
    frame = model.dirichlet[0]
    X = model.ply.reference_points()[frame.nodes]
    x = X + model.ply.u.x.array.reshape(-1, 3)[frame.nodes]
    assert np.abs(x - info["rotation"].positions(1.0, X)).max() < 1e-12
    assert np.abs(x[:, 2] - info["laminate"].z_mid[1]).max() < 1e-12
    # the vacuum load: the membrane carries 0.01 MPa over the (pre-stretched) frame area
    assert np.linalg.norm(info["vacuum"].total_force(model)) == pytest.approx(0.01 * (80 * 1.05) ** 2, rel=1e-9)
    assert summary["max_penetration_over_thickness"] < 0.05


def _stamp_case(layers=None):
    from conftest import demo_case

    die = {"name": "die", "shape": {"type": "plane", "point_mm": [0, 0, -0.6], "normal": [0, 0, 1]}}
    if layers is not None:
        die["layers"] = layers
    return demo_case({"tools": [die, {"name": "S1", "shape": {"type": "box", "center_mm": [0, 0, 5],
                                                               "half_extents_mm": [10, 10, 2]},
                                      "motion": {"control": "displacement", "direction": [0.3, 0.0, -1.0],
                                                 "start_s": 0.4,
                                                 "travel_table": {"x": [0.0, 0.2, 0.5], "y": [0.0, 1.0, 3.0]}}}],
                      "process.stroke_tool": "S1", "process.stroke_mm": 3.0})


def test_case_file_stamp_keys_delay_hold_slant_and_layers():
    from drape_fenicsx.case.build import build_tools, stroke_end_time
    from drape_fenicsx.errors import CaseError

    case = _stamp_case(layers=[0])
    die, s1 = build_tools(case)
    assert die.layers == (0,)
    assert [s1.travel_at(t) for t in (0.0, 0.4, 0.5, 0.9, 5.0)] == pytest.approx([0.0, 0.0, 0.5, 3.0, 3.0])
    assert np.allclose(s1.direction, np.array([0.3, 0.0, -1.0]) / math.hypot(0.3, 1.0))
    assert stroke_end_time(case) == pytest.approx(0.9)
    with pytest.raises(CaseError) as err:
        _stamp_case(layers=[3])
    assert "tools[0].layers" in str(err.value) and "0..0" in str(err.value)


# ----------------------------------------------------------------------------- parameter sweep
def _pull_run(F, comm):
    """Strip clamped on the left, corner forces F at the right corners: (reaction, max u_x)."""
    ply = _strip(comm)
    forces = wc.corner_forces(ply, [(20.0, -5.0), (20.0, 5.0)], F, directions=[(1, 0, 0), (1, 0, 0)])
    model = FormingModel(ply, [], dirichlet=[_clamp_left()], damping=1e-8, extras=[forces])
    solver = FormingSolver(model)
    if F < 0:
        raise RuntimeError("negative pull")
    solve_steps(model, solver, [1.0])
    ux = comm.allreduce(float(ply.u.x.array.reshape(-1, 3)[:, 0].max(initial=0.0)), op=MPI.MAX)
    return {"reaction_N": float(solver.reaction(0)[0]), "max_ux_mm": ux, "zeta_per_mm": [ux]}


def test_parameter_sweep_collects_results_in_order_reports_failures_and_plots(tmp_path):
    from drape_fenicsx.processes.sweep import parameter_sweep, plot_sweep

    res = parameter_sweep(_pull_run, [2.0, -1.0, 4.0], MPI.COMM_WORLD)
    assert [r["value"] for r in res] == [2.0, -1.0, 4.0]
    assert "negative pull" in res[1]["error"]
    assert res[0]["reaction_N"] == pytest.approx(-4.0, abs=1e-6)
    assert res[2]["max_ux_mm"] > res[0]["max_ux_mm"] > 0
    if MPI.COMM_WORLD.rank == 0:
        path = plot_sweep(res, tmp_path / "zeta.png", "corner force F [N]")
        assert path.stat().st_size > 1000


@pytest.mark.mpi
def test_sweep_on_two_ranks_runs_side_by_side_and_matches_serial_and_two_rank_runs():
    from drape_fenicsx.processes.sweep import parameter_sweep

    comm = MPI.COMM_WORLD
    values = [1.0, 3.0]
    side_by_side = parameter_sweep(_pull_run, values, comm)  # one run per rank on 2 ranks
    together = parameter_sweep(_pull_run, values, comm, groups=1)  # each run on all ranks
    serial = [_pull_run(v, MPI.COMM_SELF) for v in values]
    if comm.size > 1:
        assert [r["ranks"] for r in side_by_side] == [1, 1] and [r["group"] for r in side_by_side] == [0, 1]
        assert [r["ranks"] for r in together] == [comm.size] * 2
    for a, b, c in zip(side_by_side, together, serial):
        assert a["max_ux_mm"] == pytest.approx(c["max_ux_mm"], rel=1e-8)
        assert b["max_ux_mm"] == pytest.approx(c["max_ux_mm"], rel=1e-8)
        assert b["reaction_N"] == pytest.approx(c["reaction_N"], abs=1e-6)


def test_corner_blank_holders_press_each_corner_with_its_normal_force():
    """Four force-controlled corner pads (the membrane-preforming report Fig. 27) on a ply on the die: each pad's
    contact force is its target (1 %), and the die carries their sum."""
    from drape_fenicsx.tools import Plane, Tool

    msh, tags = structured_rectangle(MPI.COMM_WORLD, 40.0, 40.0, 8, 8)
    mat = WovenFabric((FibreTension(1000.0), FibreTension(1000.0)), ShearLaw((0.05,)))
    ply = Ply(msh, mat, T, (0.0, 90.0), facet_tags=tags)
    die = Tool("die", Plane((0.0, 0.0, -T / 2), (0.0, 0.0, 1.0)), friction=0.3)
    corners = [(-13.0, -13.0), (13.0, -13.0), (13.0, 13.0), (-13.0, 13.0)]
    holders = wc.corner_blank_holders(corners, 5.0, T / 2, 25.0,
                                      gap_mm=0.3, max_travel_mm=5.0)
    assert [h.control for h in holders] == ["force"] * 4 and holders[0].friction == 0.3
    model = FormingModel(ply, [die] + holders, damping=1e-6)
    solver = FormingSolver(model)
    # one increment: the pads close their gap and press (further increments of a free ply held
    # only by four force-controlled pads converge poorly: see the processes report)
    solve_steps(model, solver, [0.5])
    for tt in model.tool_terms[1:]:
        assert tt.press_force() == pytest.approx(25.0, rel=1e-6)
    assert -model.tool_terms[0].press_force() == pytest.approx(100.0, rel=1e-4)


def test_segmented_stamps_demo_case_parses_with_the_ncf_paper_sequence():
    """demos/segmented_stamps.toml: holders first, then the middle segment, then the slanted ones."""
    from conftest import demo_case
    from drape_fenicsx.case.build import build_tools, stroke_end_time
    from drape_fenicsx.processes.stamps import start_order, start_time

    case = demo_case(name="segmented_stamps")
    tools = build_tools(case)
    order = start_order(tools)
    assert order[:2] == ["S1", "S2"] and order[2] == "S3" and set(order[3:5]) == {"S4", "S5"}
    starts = {t.name: start_time(t) for t in tools if t.control == "displacement"}
    assert starts["S1"] < starts["S3"] < starts["S4"] < starts["S6"]
    slanted = [t for t in tools if t.name in ("S4", "S5", "S6", "S7")]
    assert all(abs(t.direction[1]) > 0.1 for t in slanted)
    assert stroke_end_time(case) == pytest.approx(0.95)
