"""The explicit scheme across partitions and restarts: the coarse, short hemisphere of
``test_checkpoint`` run with ``[solver] scheme = "explicit"`` on 1 and 2 ranks agrees to a stated
tolerance, and a run killed with SIGKILL after a checkpoint, or stopped by SIGINT / SIGTERM, and
resumed with ``drape run --resume`` ends at the uninterrupted state.

1 vs 2 ranks: central differences add the nodal forces in another order on another partition,
and the dynamics with stick-slip friction amplify round-off: in this case a random perturbation
of 1e-12 mm of the displacement after five steps changes the final state by about 1e-3 of the
largest displacement (measured serially, with and without the final equilibrium check). The
partitions therefore agree to 5e-3 of the largest displacement and 0.02 deg of max shear, not to
the 1e-8 of the implicit runs. A resumed run on the same partition repeats the same arithmetic:
1e-10.

Every run is a subprocess with a timeout (the worker of ``test_checkpoint``).
"""

import json
import signal

import numpy as np
import pytest
from test_checkpoint import final_state, run, run_killed, write_case

WORKER = str(__import__("test_checkpoint").__file__)
EXPLICIT = {"scheme": "explicit", "friction_regularisation_mm_s": 0.1,
            "explicit": {"mass_scaling": 3000.0, "output_rows": 10}}


def _case(tmp, name):
    return write_case(tmp / f"{name}.toml", tmp / name, element=12.0, stroke=12.0, checkpoint_every=2,
                      solver=EXPLICIT)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """Uninterrupted explicit runs on 1 and 2 ranks: {ranks: final-state .npz}."""
    tmp = tmp_path_factory.mktemp("explicit_reference")
    out = {}
    for ranks in (1, 2):
        r = run(ranks, WORKER, str(_case(tmp, f"ref{ranks}")), str(tmp / f"ref{ranks}.npz"), timeout=400)
        assert r.returncode == 0, r.stderr[-3000:]
        out[ranks] = tmp / f"ref{ranks}.npz"
    return out


def test_explicit_one_and_two_ranks_agree(reference):
    (k1, u1, s1), (k2, u2, s2) = final_state(reference[1]), final_state(reference[2])
    np.testing.assert_array_equal(k1, k2)
    rel = np.abs(u1 - u2).max() / np.abs(u1).max()
    print(f"explicit, 1 vs 2 ranks: max |u1 - u2| / max |u1| = {rel:.3e}, "
          f"steps {s1['explicit']['steps']} / {s2['explicit']['steps']}")
    assert s1["scheme"] == s2["scheme"] == "explicit"
    assert abs(s1["explicit"]["steps"] - s2["explicit"]["steps"]) <= 1  # the same stable-step history
    assert rel < 5e-3, rel
    assert s1["max_shear_angle_deg"] == pytest.approx(s2["max_shear_angle_deg"], abs=0.02)


def _resumed_equals_uninterrupted(ranks, case, tmp_path, reference_npz, label):
    """``drape run --resume`` of ``case`` ends at the state of ``reference_npz`` (the same partition
    repeats the same arithmetic: 1e-10) after as many steps; returns the resumed summary."""
    r = run(ranks, WORKER, str(case), str(tmp_path / "res.npz"), "--resume", timeout=400)
    assert r.returncode == 0, r.stderr[-3000:]
    (k1, u1, s1), (k2, u2, s2) = final_state(reference_npz), final_state(tmp_path / "res.npz")
    np.testing.assert_array_equal(k1, k2)
    rel = np.abs(u1 - u2).max() / np.abs(u1).max()
    print(f"explicit, {label}: resumed vs uninterrupted max |du|/max|u| = {rel:.3e}")
    assert s2["resumed_from"] is not None
    assert s2["explicit"]["steps"] == s1["explicit"]["steps"]
    assert rel < 1e-10, rel
    return s2


@pytest.mark.parametrize("ranks", [1, 2])
def test_killed_explicit_run_resumes_to_the_uninterrupted_state(tmp_path, ranks, reference):
    case = _case(tmp_path, "killed")
    out = tmp_path / "killed"
    run_killed(ranks, case, out, out / "checkpoints" / "inc_000004" / "manifest.json", timeout=300)
    assert json.loads((out / "status.json").read_text())["status"] == "running"
    assert not (out / "summary.json").exists()

    s2 = _resumed_equals_uninterrupted(ranks, case, tmp_path, reference[ranks], f"{ranks} rank(s), SIGKILL")
    assert s2["resumed_from"]["increment"] >= 4
    assert json.loads((out / "status.json").read_text())["status"] == "complete"


@pytest.mark.parametrize("ranks,sig", [(1, signal.SIGTERM), (2, signal.SIGINT)])
def test_interrupted_explicit_run_stops_with_a_checkpoint_and_resumes(tmp_path, ranks, sig, reference):
    """A signal stops the explicit run at an output row on every rank: exit 128 + signal, a
    checkpoint, status ``interrupted``; ``--resume`` ends at the uninterrupted state."""
    from test_faults import run_interrupted, status

    case = _case(tmp_path, "signalled")
    out = tmp_path / "signalled"
    code, _, stderr = run_interrupted(ranks, case, out, sig, after_rows=3, timeout=300)
    assert code == 128 + sig, (code, stderr[-3000:])
    st = status(out)
    assert st["status"] == "interrupted" and st["signal"] == signal.Signals(sig).name, st
    assert (out / "checkpoints").is_dir() and not (out / "summary.json").exists()

    _resumed_equals_uninterrupted(ranks, case, tmp_path, reference[ranks],
                                  f"{ranks} rank(s), {signal.Signals(sig).name}")
    assert status(out)["status"] == "complete"


# a UD ply with viscous bending (the placeholders of drape_fenicsx.materials_ud): its moments
# depend on the curvature of the last step, which a resumed run must have again
UD_VISCOUS_BENDING = {
    "materials.ud": {"type": "ud", "fibre_tension": {"stiffness_N_per_mm": 2000.0, "compression_factor": 0.01},
                     "transverse_stiffness_N_per_mm": 2.0, "shear": {"polynomial_N_per_mm": [0.05]},
                     "bending": {"D1_Nmm": 2.0, "D2_Nmm": 0.2, "viscosity_Nmm_s": 1.0}},
    "plies.ply0.material": "ud", "plies.ply0.fibre_angles_deg": [0.0]}


def test_resumed_explicit_run_with_rate_dependent_bending_ends_at_the_uninterrupted_state(tmp_path):
    from test_faults import run_interrupted

    def case(name):
        return write_case(tmp_path / f"{name}.toml", tmp_path / name, element=12.0, stroke=12.0, checkpoint_every=2,
                          solver=EXPLICIT, changes=UD_VISCOUS_BENDING)

    r = run(1, WORKER, str(case("ref")), str(tmp_path / "ref.npz"), timeout=400)
    assert r.returncode == 0, r.stderr[-3000:]
    code, _, stderr = run_interrupted(1, case("stopped"), tmp_path / "stopped", signal.SIGTERM, after_rows=3,
                                      timeout=300)
    assert code == 128 + signal.SIGTERM, (code, stderr[-3000:])
    _resumed_equals_uninterrupted(1, tmp_path / "stopped.toml", tmp_path, tmp_path / "ref.npz",
                                  "UD with viscous bending")
