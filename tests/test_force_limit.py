"""A press with a force limit (``[process] stroke_force_limit_N``): the stroke ends at the first
increment whose stroke-tool force reaches the limit (explicit: within the first tenth of an
output row whose mean force does), the run ends there on every rank with its outputs, and the
summary and the report say so.

The coarse, short hemisphere: an unlimited run gives the force-stroke path; a limit between two
of its recorded forces must stop the limited run at the later of the two increments (explicit:
inside that row, whose force is the mean of its tenths), on the same path (the runs are identical
up to there).
"""

import json

import numpy as np
import pytest
from mpi4py import MPI

from conftest import demo_case
from drape_fenicsx.case.build import build_simulation

EXPLICIT = {"solver.scheme": "explicit", "solver.friction_regularisation_mm_s": 0.1,
            "solver.explicit": {"mass_scaling": 3000.0, "output_rows": 12}}


def _case(out, limit=None, explicit=False):
    changes = {"mesh.element_size_mm": 12.5, "process.stroke_mm": 14.0, "tools.punch.motion.travel_mm": 14.0,
               "output": {"directory": str(out), "png": False, "vtx": False}}
    if limit is not None:
        changes["process.stroke_force_limit_N"] = limit
    if explicit:
        changes.update(EXPLICIT)
    return demo_case(changes)


def _run(out, comm, limit=None, explicit=False):
    sim = build_simulation(_case(out, limit, explicit), comm, progress=False)
    return sim, sim.run()


def _limit_between_rows(history, fraction=0.6):
    """A limit halfway between the punch forces of two rows past ``fraction`` of the run, and the
    index of the row that must be the last one."""
    forces = np.array([r["punch_force_N"] for r in history])
    k = int(fraction * len(forces))
    while forces[k + 1] <= np.max(forces[: k + 1]):  # a new maximum: the first crossing is row k + 1
        k += 1
    return 0.5 * (np.max(forces[: k + 1]) + forces[k + 1]), k + 1


@pytest.mark.parametrize("explicit", [False, True], ids=["implicit", "explicit"])
def test_the_stroke_stops_at_the_first_increment_over_the_force_limit(tmp_path, explicit):
    full_sim, full = _run(tmp_path / "full", MPI.COMM_SELF, explicit=explicit)
    rows = full_sim.history
    assert full["stroke_force_limit"] is None
    limit, last = _limit_between_rows(rows)

    sim, s = _run(tmp_path / "limited", MPI.COMM_SELF, limit=limit, explicit=explicit)
    stop = s["stroke_force_limit"]
    assert stop["reached"] and stop["limit_N"] == pytest.approx(limit)
    assert len(sim.history) == last + 1  # stopped in the first row over the limit, not later
    assert stop["force_N"] >= limit > max(r["punch_force_N"] for r in sim.history[:-1])
    if explicit:  # within that row, after at least a tenth of it
        tenth = (rows[last]["time_s"] - rows[last - 1]["time_s"]) / 10
        assert rows[last - 1]["time_s"] + tenth <= stop["time_s"] <= rows[last]["time_s"] + 1e-9
        assert sim.history[-1]["steps"] <= rows[last]["steps"]
    else:
        assert sim.history[-1]["punch_force_N"] == stop["force_N"]
        assert stop["stroke_mm"] == pytest.approx(rows[last]["stroke_mm"])
    assert stop["stroke_mm"] < full["stroke_mm"] - 1.0
    assert s["stroke_mm"] == pytest.approx(stop["stroke_mm"])
    # the same path up to there (explicit: the same steps, one rank)
    np.testing.assert_allclose([r["punch_force_N"] for r in sim.history[:-1]],
                               [r["punch_force_N"] for r in rows[:last]], rtol=1e-9)
    # the outputs of a finished run, at the stop
    folder = tmp_path / "limited"
    assert json.loads((folder / "status.json").read_text())["status"] == "complete"
    saved = json.loads((folder / "summary.json").read_text())["stroke_force_limit"]
    assert saved["reached"] and saved["stroke_mm"] == pytest.approx(stop["stroke_mm"])
    assert "STROKE STOPPED AT THE FORCE LIMIT" in (folder / "report.md").read_text()
    if explicit:  # the equilibrium check ran at the stopped state
        assert s["explicit"]["equilibrium_check"]["attempts"]


def test_a_limit_above_the_peak_force_changes_nothing(tmp_path):
    _, full = _run(tmp_path / "full", MPI.COMM_SELF)
    _, s = _run(tmp_path / "high", MPI.COMM_SELF, limit=10.0 * full["peak_tool_forces_N"]["punch"] + 1.0)
    assert not s["stroke_force_limit"]["reached"]
    assert s["stroke_mm"] == pytest.approx(full["stroke_mm"])
    assert s["max_shear_angle_deg"] == pytest.approx(full["max_shear_angle_deg"], rel=1e-9)
    assert "not reached" in (tmp_path / "high" / "report.md").read_text()


@pytest.mark.mpi
@pytest.mark.parametrize("explicit", [False, True], ids=["implicit", "explicit"])
def test_two_ranks_stop_together_at_the_force_limit(tmp_path_factory, explicit):
    """Every rank ends at the same row (the row force is reduced over the ranks: no rank goes on
    alone), at the stroke of the serial run (implicit: the same path; explicit: within a row)."""
    comm = MPI.COMM_WORLD
    assert comm.size == 2
    tmp = comm.bcast(tmp_path_factory.mktemp("force_limit") if comm.rank == 0 else None, root=0)
    serial = None
    if comm.rank == 0:
        sim1, _ = _run(tmp / "full1", MPI.COMM_SELF, explicit=explicit)
        limit, last = _limit_between_rows(sim1.history)
        serial = (limit, last, sim1.history[last]["stroke_mm"])
    limit, last, stroke = comm.bcast(serial, root=0)
    sim, s = _run(tmp / "limited2", comm, limit=limit, explicit=explicit)
    strokes = comm.allgather(s["stroke_mm"])
    assert strokes[0] == strokes[1] and s["stroke_force_limit"]["reached"]
    tolerance = 1e-9 if not explicit else 1.01 * 14.0 / 12  # one output row of the explicit run
    assert s["stroke_mm"] == pytest.approx(stroke, abs=tolerance)
