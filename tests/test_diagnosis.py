"""Model-discrepancy diagnosis: a fast subset of the proof suite and unit checks.

The synthetic recordings come from the proof suite's own generators
(``benchmarks/diagnosis/twin_generators``: a discrete pin-joint net, a discrete heavy chain and a
friction bench with their own laws), not from the diagnosis forward models, so that a test
cannot pass by fitting the law that made its data. The full suite (every case, 4 seeds, 1-5 %
noise) is ``benchmarks/diagnosis/proof_suite.py``; its numbers are in
``benchmarks/diagnosis/RESULTS.md``.

Run the 2-rank test with
    .venv/bin/mpirun -n 2 .venv/bin/python -m pytest -m mpi --with-mpi tests/test_diagnosis.py
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import read_strict_json

import drape_fenicsx  # noqa: F401
from drape_fenicsx.diagnosis.engine import diagnose
from drape_fenicsx.diagnosis.recordings import (Observation, load_recording, load_recordings, nearest_values, register,
                                                write_curves, write_field)
from drape_fenicsx.errors import CaseError

BENCH = Path(__file__).resolve().parents[1] / "benchmarks" / "diagnosis"
sys.path.insert(0, str(BENCH))
import cases as C  # noqa: E402
from twin_generators import bench  # noqa: E402
from twin_generators.noise import add_noise  # noqa: E402


def _case(test, cid):
    return next(c for c in C.ALL[test] if c["id"] == cid)


def _run(test, cid, noise=0.03, seed=0):
    case = _case(test, cid)
    truth = case["make"]()
    obs = add_noise(truth, noise, np.random.default_rng([seed, 7]))
    return truth, obs, diagnose(C.forward(test, obs, case))


def _heldout_error(d, truth):
    y = np.concatenate([o.y for o in truth])
    out = ~d.fit_mask
    return (np.sqrt(np.mean((d.predictions["before"][out] - y[out]) ** 2)),
            np.sqrt(np.mean((d.predictions["after"][out] - y[out]) ** 2)))


def _bound_free(v):
    """No reported finding with a parameter at a bound or with an uncertainty larger than its value."""
    params = {p["name"]: p for p in v["final"]["parameters"]}
    for f in v["findings"]:
        if f["flexible"]:
            continue
        for name, p in params.items():
            if name.startswith(f["term"] + "."):
                assert not p["at_bound"], name
                assert np.isfinite(p["std"]) and p["std"] <= abs(p["value"]), name


# ----------------------------------------------------------------------------- naming and levels
@pytest.mark.parametrize("seed", [0, 1])
def test_rate_effect_of_another_shape_named_by_its_signature(seed):
    """A power-law rate effect (not the library's linear or Hersey law): the mechanism is named,
    the refit reaches the noise level, the held-out condition is predicted better."""
    truth, obs, d = _run("friction_rig", "rig_rate_power_law", seed=seed)
    v = d.verdict
    assert v["level"] in ("explained", "partly"), v["message"]
    assert v["chosen_mechanisms"] == ["rate"]
    assert v["improvement"]["fit"]["after"]["rms_over_noise"] < 1.3
    assert v["adequacy_final"]["adequate"]  # on the fitted recordings
    e0, e1 = _heldout_error(d, truth)
    assert e1 < 0.5 * e0
    if v["level"] == "partly":  # what is left is the held-out condition or the law, and the verdict says so
        assert ("held-out recordings are still mispredicted" in v["message"]
                or "no law of that shape" in v["message"]), v["message"]
    _bound_free(v)


def test_exponential_jamming_is_large_shear_not_area_locking():
    """Exponential jamming (no library law of this shape) is named shear stiffening at large angles."""
    _, _, d = _run("bias_extension", "bias_exponential_jamming", seed=0)
    v = d.verdict
    assert v["chosen_mechanisms"][:1] == ["large_shear"], v["message"]
    assert len(v["chosen_mechanisms"]) == 1  # no compensating second term
    law = v["findings"][0]["law"]
    assert law["flexible"] is not None and law["forms"], law  # library laws compared with the flexible term
    _bound_free(v)


def test_zone_boundary_bending_named_when_the_flexible_slip_cannot_follow_it():
    """Yarn bending at the zone boundaries (energy in the net's boundary cells, three specimen
    sizes): the specimen-size mechanism's flexible term is a clamp slip, which cannot take this
    shape; its library law can, and it stands for the mechanism. The rate dependence that the
    sizes alias at one crosshead speed is reported with it, with a speed change to separate them."""
    truth, _, d = _run("bias_extension", "bias_zone_boundary_bending", noise=0.01, seed=0)
    v = d.verdict
    assert v["chosen_mechanisms"] == ["specimen_size"], v["message"]
    f = v["findings"][0]
    assert f["term"] == "boundary_bending", f["term"]
    assert v["improvement"]["fit"]["after"]["rms_over_noise"] < 1.3
    e0, e1 = _heldout_error(d, truth)
    assert e1 < 0.3 * e0
    if f["set"]:
        assert "speed" in f["separating_experiment"]["best"]["description"], f["separating_experiment"]
    _bound_free(v)


@pytest.mark.parametrize("test,cid", [("friction_rig", "rig_null"), ("bias_extension", "bias_null"),
                                      ("bias_extension", "bias_sizes_null")])
def test_null_cases_no_discrepancy(test, cid):
    _, _, d = _run(test, cid, seed=3)
    assert d.level == "none", d.verdict["message"]
    assert d.verdict["message"].startswith("no discrepancy")
    assert d.verdict["chosen_terms"] == [] and not d.detected


@pytest.mark.parametrize("test,cid", [("friction_rig", "rig_resonance"), ("bias_extension", "bias_load_cell_drift")])
def test_out_of_library_effects_are_not_reported_explained(test, cid, tmp_path):
    """A drive resonance and a load-cell drift: no library term; the verdict says where, the GP
    discrepancy quantifies it and the report draws it."""
    from drape_fenicsx.diagnosis.report import write_report

    _, _, d = _run(test, cid, seed=0)
    v = d.verdict
    assert v["level"] in ("unexplained", "partly"), v["message"]
    assert "located at" in v["message"]
    paths = write_report(d, tmp_path)
    assert "discrepancy" in paths["figures"] and Path(paths["figures"]["discrepancy"]).is_file()
    assert "Adequacy of the final model" in (tmp_path / "report.md").read_text()
    _bound_free(v)


def test_natural_curl_absorbed_by_a_flexible_bending_law_is_only_partly_explained():
    """A natural curl (moment-free curvature, outside the library) at 5 % noise: the flexible
    M(kappa) term fits it down to the noise, but no library law of nonlinear bending does, so the
    verdict does not call it explained."""
    _, _, d = _run("cantilever", "cant_natural_curl", noise=0.05, seed=3)
    assert d.verdict["adequacy_final"]["adequate"]  # no misfit left: the level is set by the law
    v = d.verdict
    assert v["level"] in ("unexplained", "partly"), v["message"]
    for f in v["findings"]:
        if f["flexible"]:
            assert not f["law"]["library_form_adequate"]
            assert "no law of that shape" in v["message"], v["message"]
    _bound_free(v)


def test_tare_error_marked_as_decoy_in_the_verdict_line():
    _, _, d = _run("bias_extension", "bias_tare_error", seed=0)
    v = d.verdict
    assert v["chosen_mechanisms"] == ["offset"], v["message"]
    assert v["findings"][0]["kind"] == "artefact"
    assert "[decoy" in v["message"]


def test_collinear_design_gives_a_set_and_the_separating_experiment():
    """Pressure and temperature rise together in this design: a temperature effect cannot be told
    from a pressure effect; the verdict names both and the condition that would separate them."""
    design = [dict(pressure_MPa=0.05, temperature_C=20.0), dict(pressure_MPa=0.1, temperature_C=60.0),
              dict(pressure_MPa=0.2, temperature_C=100.0), dict(pressure_MPa=0.15, temperature_C=80.0)]
    truth = bench.recordings(bench.Truth(lambda p, v, T, th: (0.25 + C._temp_sigmoid(T)) * p), design, C.SPEEDS,
                             held_out=(3,))
    obs = add_noise(truth, 0.02, np.random.default_rng(0))
    from drape_fenicsx.diagnosis.forward_friction import FrictionRigModel

    v = diagnose(FrictionRigModel(obs)).verdict
    f = v["findings"][0]
    named = {f["mechanism"]} | {x["mechanism"] for x in f["set"]}
    assert {"temperature", "pressure"} <= named, v["message"]
    exp = f["separating_experiment"]["best"]
    assert exp is not None and exp["min_separation_sd"] > 3.0
    assert "would separate them" in v["message"]


def test_clamp_rotation_needs_consent():
    """A clamp rotation on a clamp declared rigid is not offered unless the case consents."""
    _, _, d = _run("cantilever", "cant_clamp_rotation_not_declared", noise=0.02, seed=1)
    v = d.verdict
    assert "clamp" not in v["chosen_mechanisms"]
    assert v["level"] in ("unexplained", "partly"), v["message"]
    assert 'consent = ["clamp_rotation"]' in v["message"]
    _, _, d = _run("cantilever", "cant_clamp_rotation_consented", noise=0.02, seed=1)
    assert d.verdict["chosen_mechanisms"][:1] == ["clamp"], d.verdict["message"]
    assert "[decoy" in d.verdict["message"]


def test_forgotten_weight_not_detectable_and_its_scaling_stated():
    """A heavier fabric than stated (900 vs 743 g/m^2): no discrepancy, and the report says that an
    error in the areal weight is not detectable and that the fitted stiffness scales with it."""
    _, _, d = _run("cantilever", "cant_forgotten_weight", noise=0.02, seed=1)
    v = d.verdict
    assert v["level"] == "none", v["message"]
    row = {r["input"]: r for r in v["stated_inputs"]}["areal_weight_scale"]
    assert row["detectable"] is False
    (s,) = [s for s in row["parameter_scaling"] if s["parameter"] == "D"]
    assert s["dlnp_dlnu"] == pytest.approx(1.0, abs=0.05)
    assert "NOT detectable" in row["sentence"] and "D ~ u^1.00" in row["sentence"]


# ----------------------------------------------------------------------------- the decision rules
def _toy(y, x, cands, held=None, sigma=0.05):
    from drape_fenicsx.calibration.core import Parameter
    from drape_fenicsx.diagnosis.candidates import ForwardModel

    xs = [x] + ([held[0]] if held is not None else [])

    class Toy(ForwardModel):
        def predict(self, theta, terms=None):
            terms = terms or {}
            out = []
            for xx in xs:
                f = theta[0] + theta[1] * xx
                for k, fn in FUNCS.items():
                    if k in terms:
                        f = f + float(terms[k][0]) * fn(xx)
                out.append(f)
            return np.concatenate(out)

    obs = [Observation("toy", x, y, np.full(x.size, sigma))]
    if held is not None:
        obs.append(Observation("toy:held", held[0], held[1], np.full(held[0].size, sigma), held_out=True))
    return Toy("toy", [Parameter("a", 0.5, -10, 10, typical=1.0), Parameter("b", 0.5, -10, 10, typical=1.0)],
               cands, obs)


FUNCS = {"quad": lambda x: x ** 2, "cubic": lambda x: x ** 3, "decoy": lambda x: np.sin(7 * x)}


def _cands(*keys, **bounds):
    from drape_fenicsx.calibration.core import Parameter
    from drape_fenicsx.diagnosis.candidates import Candidate

    return [Candidate(k, k, k, (Parameter("c", 0.0, *bounds.get(k, (-10, 10)), typical=1.0),), decoy=k == "decoy")
            for k in keys]


def test_lm_matches_nested_lr_on_linear_toy():
    """Linear model: LM = LR exactly; under the null LM ~ chi^2(1) (mean 1, 95 % quantile 3.84)."""
    x = np.linspace(0.0, 1.0, 40)
    lms = []
    rng = np.random.default_rng(0)
    for k in range(200):
        c_true = 0.3 if k == 0 else 0.0
        y = 1.0 + 2.0 * x + c_true * x ** 2 + rng.normal(0, 0.05, x.size)
        d = diagnose(_toy(y, x, _cands("quad", "decoy")), max_terms=1, fd_rel_step=1e-3, n_null=20)
        s = {s.key: s for s in d.scores}["quad"]
        if k == 0:
            rf = [rf for rf in d.refits if rf.key == "quad"]
            assert rf, "the concealed quadratic term must be refitted"
            assert s.statistic == pytest.approx(rf[0].lr, rel=1e-4)
            assert d.chosen == ["quad"]
        else:
            lms.append(s.statistic)
    lms = np.array(lms)
    assert 0.8 < lms.mean() < 1.25
    assert 0.01 < np.mean(lms > 3.841) < 0.1


def test_no_compensating_second_term():
    """A quadratic truth: the cubic that BIC might also take is not added (cross-validation gate)."""
    x = np.linspace(0.0, 1.0, 60)
    extra = 0
    for seed in range(6):
        y = 1.0 + 2.0 * x + 0.4 * x ** 2 + np.random.default_rng(seed).normal(0, 0.05, x.size)
        d = diagnose(_toy(y, x, _cands("quad", "cubic", "decoy")), max_terms=2, fd_rel_step=1e-3, n_null=20)
        assert d.chosen[:1] in (["quad"], ["cubic"])
        extra += len(d.chosen) > 1
    assert extra <= 1


def test_parameter_at_its_bound_is_not_a_finding():
    """The only candidate can fit the data only at its bound: flagged and not reported as found."""
    x = np.linspace(0.0, 1.0, 60)
    y = 1.0 + 2.0 * x + 0.6 * x ** 2 + np.random.default_rng(1).normal(0, 0.02, x.size)
    d = diagnose(_toy(y, x, _cands("quad", quad=(0.0, 0.2)), sigma=0.02), max_terms=1, fd_rel_step=1e-3, n_null=20)
    v = d.verdict
    assert v["chosen_terms"] == [] and v["level"] == "unexplained", v["message"]
    assert any("at its bound" in f for r in v["rejected"] for f in r.get("flags", [])) or \
        any("bound" in r["reason"] for r in v["rejected"])


def test_a_term_made_redundant_by_a_later_one_is_dropped_and_the_model_refitted():
    """Chosen first, the quadratic (bounded below by 0) is at its bound once the cubic is fitted with
    it: it is not reported as found, and the final model is the cubic alone, refitted."""
    from drape_fenicsx.diagnosis.engine import _drop_unidentified, _fit, _Spec

    x = np.linspace(0.0, 1.0, 60)
    y = 1.0 + 2.0 * x - 0.3 * x ** 2 + 0.8 * x ** 3 + np.random.default_rng(2).normal(0, 0.02, x.size)
    forward = _toy(y, x, _cands("quad", "cubic", quad=(0.0, 10.0)), sigma=0.02)
    fit, s_fit = np.ones(x.size, bool), np.full(x.size, 0.02)
    chosen, mechs = ["quad", "cubic"], ["quad", "cubic"]
    findings = [{"round": 1, "mechanism": "quad", "term": "quad"}, {"round": 2, "mechanism": "cubic", "term": "cubic"}]
    spec = _Spec(forward, chosen)
    joint = _fit(spec, forward.observations, fit, s_fit, None, 200)
    assert joint.at_bound[spec.parameters.index(next(p for p in spec.parameters if p.name == "quad.c"))]
    rejected = []
    result, spec = _drop_unidentified(findings, chosen, mechs, rejected, joint, spec, forward, forward.observations,
                                      fit, s_fit, 200, lambda *a: None)
    assert chosen == mechs == ["cubic"] and [f["term"] for f in findings] == ["cubic"]
    assert rejected[0]["term"] == "quad" and "at its bound" in rejected[0]["flags"][0]
    assert spec.keys == ["cubic"] and [p.name for p in spec.parameters] == ["a", "b", "cubic.c"]
    alone = _fit(_Spec(forward, ["cubic"]), forward.observations, fit, s_fit, None, 200)
    np.testing.assert_allclose(result.values, alone.values, rtol=1e-6, atol=1e-8)
    assert result.chi2 < joint.chi2 * 1.5


def test_held_out_worse_test_holds_its_level_and_sees_a_worse_prediction():
    """Two fixed predictions of 12 held-out points with equally large true errors (one a
    permutation of the other): over 4,000 noise draws "worse" is said at its level, alpha = 0.025;
    a prediction off by 2.5 more noise sd at every point is called worse almost always. A
    margin rule on the error sums (more than 5 % + 1 larger) says "worse" in far more draws."""
    from drape_fenicsx.diagnosis.engine import _held_out

    rng = np.random.default_rng(0)
    m, alpha = 12, 0.025
    b0 = rng.normal(0.0, 1.0, m)
    b0 -= b0.mean()
    fit, s = np.zeros(m, bool), np.ones(m)
    worse_same, worse_off, margin = 0, 0, 0
    draws = 4000
    for _ in range(draws):
        y = rng.normal(0.0, 1.0, m)
        h = _held_out([], fit, y, s, b0, b0[::-1], alpha)
        worse_same += h["worse_after"]
        margin += h["error_chi2_after"] > 1.05 * h["error_chi2_before"] + 1.0
        worse_off += _held_out([], fit, y, s, b0, b0 + 2.5, alpha)["worse_after"]
    assert 0.015 < worse_same / draws < 0.035, worse_same
    assert worse_off / draws > 0.95, worse_off
    assert margin / draws > 0.2, margin


def test_held_out_recordings_judge_the_refit():
    """A cubic fits a sine-shaped effect on x in [0, 1] but mispredicts x in [1.5, 2.5]: the verdict
    says that the refit worsens the held-out recordings and reports no finding."""
    x = np.linspace(0.0, 1.0, 50)
    xh = np.linspace(1.5, 2.5, 20)
    truth = lambda t: 1.0 + 2.0 * t + 0.3 * np.sin(3.0 * t)  # noqa: E731
    rng = np.random.default_rng(4)
    y = truth(x) + rng.normal(0, 0.01, x.size)
    yh = truth(xh) + rng.normal(0, 0.01, xh.size)
    d = diagnose(_toy(y, x, _cands("cubic"), held=(xh, yh), sigma=0.01), max_terms=1, fd_rel_step=1e-3, n_null=20)
    v = d.verdict
    assert v["refit_terms"] == ["cubic"]
    assert v["held_out"]["worse_after"], v["held_out"]
    assert v["chosen_terms"] == [] and v["level"] == "unexplained"
    assert "worsens the held-out recordings" in v["message"]


def test_recordings_round_trip(tmp_path):
    obs = [Observation("rig:a", [1.0, 2.0, 5.0], [3.0, 3.5, 4.0], [0.1, 0.1, 0.12], {"pressure_MPa": 0.1}),
           Observation("rig:b", [1.0, 2.0], [5.0, 6.0], [0.2, 0.2], {"pressure_MPa": 0.2}, held_out=True)]
    side = write_curves(tmp_path / "speeds", obs, test="friction_rig", x="speed_mm_s", y="force_N", units=("mm/s", "N"),
                        write_sigma=True)
    back = load_recording(side)
    assert [o.name for o in back] == ["speeds:a", "speeds:b"]
    for a, b in zip(obs, back):
        np.testing.assert_allclose(a.x, b.x)
        np.testing.assert_allclose(a.y, b.y)
        np.testing.assert_allclose(a.sigma, b.sigma)
        assert a.conditions == b.conditions and a.held_out == b.held_out
    f = Observation("shear", np.arange(3.0), [1.0, -2.0, 4.0], None, {"punch_speed_mm_s": 10.0}, "field",
                    "shear_angle_deg", "forming", coords=np.arange(9.0).reshape(3, 3), frame="formed")
    write_field(tmp_path / "shear", f, noise={"relative": 0.05}, unit="deg")
    g = load_recording(tmp_path / "shear.toml")[0]
    np.testing.assert_allclose(g.coords, f.coords)
    np.testing.assert_allclose(g.sigma, 0.05 * 4.0)
    assert len(load_recordings(tmp_path)) == 3
    assert len(load_recordings(tmp_path, test="forming")) == 1


def test_gp_inputs_take_a_condition_some_recordings_leave_to_its_default():
    """Two rig curves state no fibre angle (the model's default, 0 deg), one states 45 deg: the
    discrepancy test sees the angle as an input (filled with the mean of the stated values it
    was constant and dropped)."""
    from drape_fenicsx.diagnosis import discrepancy as gp
    from drape_fenicsx.diagnosis.forward_friction import FrictionRigModel

    v = np.array([1.0, 2.0, 5.0])
    obs = [Observation("rig:a", v, np.ones(3), 0.1, {"pressure_MPa": 0.1}),
           Observation("rig:b", v, np.ones(3), 0.1, {"pressure_MPa": 0.2}),
           Observation("rig:c", v, np.ones(3), 0.1, {"pressure_MPa": 0.1, "relative_angle_deg": 45.0})]
    model = FrictionRigModel(obs)
    _, names = gp.inputs(obs)
    assert "relative_angle_deg" not in names
    U, names = gp.inputs(obs, [model.conditions_of(o) for o in obs])
    assert names == ["abscissa", "pressure_MPa", "relative_angle_deg"]
    np.testing.assert_allclose(U[:, 2], [0, 0, 0, 0, 0, 0, 1, 1, 1])
    R, _ = gp.inputs(obs, [model.conditions_of(o) for o in obs], raw=True)
    np.testing.assert_allclose(R[:, 2], [0, 0, 0, 0, 0, 0, 45, 45, 45])


def test_measurement_order_round_trips_and_names_wear_over_the_test_sequence(tmp_path):
    """Pull-through friction with wear (friction falls 1.2 % per 100 mm slid over the whole test
    sequence), the points measured in a random order: the run index written to and read from
    the recording's ``order`` column. With it the diagnosis names the drift over the test
    sequence, marked as a test artefact; the same data without the order have no candidate for
    it (unexplained), and with the drift terms left out of the library the discrepancy is said
    to follow the measurement order alone. A non-finite run index is a CaseError."""
    from drape_fenicsx.diagnosis.forward_friction import FrictionRigModel

    speeds = np.array([0.5, 1.0, 2.0, 5.0, 10.0, 20.0])
    conds = [(0.05, 20.0), (0.1, 20.0), (0.2, 20.0), (0.1, 60.0), (0.1, 100.0)]
    runs = np.random.default_rng(4).permutation(len(conds) * speeds.size).reshape(len(conds), -1) + 1.0
    rng = np.random.default_rng(11)
    obs = []
    for i, (p, T) in enumerate(conds):
        F = 2 * 40.0 * 12.0 * 0.25 * p * (1.0 - 0.12 * 20.0 * runs[i] * 1e-3)
        s = 0.015 * F
        obs.append(Observation(f"rig:c{i}", speeds, F + rng.normal(0.0, 1.0, F.size) * s, s,
                               {"pressure_MPa": p, "temperature_C": T}, order=runs[i]))
    side = write_curves(tmp_path / "rig", obs, test="friction_rig", x="speed_mm_s", y="force_N", write_sigma=True)
    back = load_recording(side)
    for a, b in zip(obs, back):
        np.testing.assert_allclose(a.order, b.order)

    from drape_fenicsx.diagnosis.report import write_report

    d = diagnose(FrictionRigModel(back, length_mm=40.0, width_mm=12.0))
    write_report(d, tmp_path / "report")
    assert (tmp_path / "report" / "fig_order.png").is_file()
    v = d.verdict
    assert v["level"] in ("explained", "partly"), v["message"]
    assert v["message"].split(":")[1].strip().startswith("drift or wear over the test sequence"), v["message"]
    assert "[decoy: a test artefact" in v["message"], v["message"]

    v = diagnose(FrictionRigModel([dataclasses.replace(o, order=None) for o in back])).verdict
    assert v["level"] == "unexplained", v["message"]

    model = FrictionRigModel(back)
    model.candidates = [c for c in model.candidates if c.mechanism != "sequence"]
    v = diagnose(model).verdict
    assert v["level"] == "unexplained", v["message"]
    assert "measurement order alone" in v["message"], v["message"]

    text = side.with_suffix(".csv").read_text().splitlines()
    text[3] = ",".join(text[3].split(",")[:-1] + ["nan"])
    side.with_suffix(".csv").write_text("\n".join(text) + "\n")
    with pytest.raises(CaseError, match=r"rig\.csv.*\[order\].*non-finite"):
        load_recording(side)


def test_friction_drift_scales_the_force_linearly_over_the_order_and_needs_every_order():
    """The drift law scales the pull force by 1 - w (n - n_first) / (n_last - n_first) exactly; its
    flexible version is a monotone change over the order; both exist only when every fitted
    recording states its order (a held-out one may leave it out)."""
    from drape_fenicsx.diagnosis.forward_friction import FrictionRigModel

    v = np.array([1.0, 2.0, 5.0])
    obs = [Observation("rig:a", v, np.ones(3), 0.1, {"pressure_MPa": 0.1}, order=[3.0, 1.0, 5.0]),
           Observation("rig:b", v, np.ones(3), 0.1, {"pressure_MPa": 0.2}, order=[2.0, 6.0, 4.0]),
           Observation("rig:c", v, np.ones(3), 0.1, {"pressure_MPa": 0.3}, held_out=True)]
    model = FrictionRigModel(obs)
    keys = {c.key for c in model.candidates}
    assert {"friction_drift", "flex:sequence", "flex:sequence-"} <= keys
    theta = [0.25]
    f0 = model.predict(theta)
    f1 = model.predict(theta, {"friction_drift": [0.2]})
    u = (np.array([3.0, 1.0, 5.0, 2.0, 6.0, 4.0]) - 1.0) / 5.0
    np.testing.assert_allclose(f1[:6], f0[:6] * (1.0 - 0.2 * u), rtol=1e-14)
    np.testing.assert_allclose(f1[6:], f0[6:], rtol=1e-14)       # no order: no drift
    q = len(model.candidate("flex:sequence-").parameters)
    g = model.predict(theta, {"flex:sequence-": -0.01 * np.ones(q)})[:6] / f0[:6]
    n = np.array([3.0, 1.0, 5.0, 2.0, 6.0, 4.0])
    assert np.all(np.diff(g[np.argsort(n)]) <= 1e-15) and g.max() <= 1.0 + 1e-15 and g.min() < 1.0
    obs[1] = dataclasses.replace(obs[1], order=None)
    assert not {c.key for c in FrictionRigModel(obs).candidates} & {"friction_drift", "flex:sequence"}


@pytest.mark.parametrize("ranks", [1, 2])
def test_a_bad_measurement_order_is_one_clean_error_on_every_rank(tmp_path, ranks):
    """`drape diagnose` on a recording whose ``order`` column has an empty entry: exit 2 with one
    message naming the CSV and the key, on 1 and on 2 ranks (mpirun, a timeout fails a hang), and
    no results folder written."""
    import csv
    import shutil
    import subprocess

    from test_checkpoint import ENV, REPO, _cmd

    rec = tmp_path / "rec"
    shutil.copytree(REPO / "demos" / "recordings_friction", rec)
    rows = list(csv.reader(open(rec / "pull_through.csv")))
    rows[0].append("run")
    for i, row in enumerate(rows[1:]):
        row.append("" if i == 3 else str(i + 1))
    with open(rec / "pull_through.csv", "w", newline="") as fh:
        csv.writer(fh).writerows(rows)
    side = rec / "pull_through.toml"
    side.write_text(side.read_text().replace('sigma = "sigma"\n', 'sigma = "sigma"\norder = "run"\n', 1))
    out = tmp_path / "out"
    r = subprocess.run(_cmd(ranks, "-m", "drape_fenicsx", "diagnose", str(REPO / "demos" / "diagnose_friction.toml"),
                            "--recordings", str(rec), "--output", str(out)),
                       cwd=tmp_path, env=ENV, capture_output=True, text=True, timeout=120, start_new_session=True)
    assert r.returncode == 2, (r.returncode, r.stderr[-3000:])
    assert "Traceback" not in r.stderr, r.stderr[-3000:]
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("drape: ")]
    assert len(lines) == 1 and "pull_through.csv" in lines[0] and "[order]" in lines[0], r.stderr[-3000:]
    assert not out.exists()


def test_malformed_sidecars_name_file_key_range(tmp_path):
    obs = [Observation("r:a", [1.0, 2.0], [3.0, 4.0], None, {"pressure_MPa": 0.1})]
    side = write_curves(tmp_path / "bad", obs, test="friction_rig", x="speed_mm_s", y="force_N",
                        noise={"relative": 0.03})
    text = side.read_text()
    side.write_text(text.replace("relative = 0.03", "relative = 2.0"))
    with pytest.raises(CaseError) as e:
        load_recording(side)
    msg = str(e.value)
    assert "bad.toml" in msg and "noise.relative" in msg and "0 .. 1" in msg
    side.write_text(text.replace("version = 1", "version = 3"))
    with pytest.raises(CaseError, match=r"bad\.toml.*\[version\].*allowed: 1"):
        load_recording(side)
    side.write_text(text.replace('x = "speed_mm_s"', 'x = "velocity"'))
    with pytest.raises(CaseError, match=r"\[x\] column 'velocity' not in the CSV header"):
        load_recording(side)
    side.write_text(text.replace('test = "friction_rig"', 'test = "tensile"'))
    with pytest.raises(CaseError, match=r"\[test\].*friction_rig"):
        load_recording(side)
    side.write_text("colour = 'red'\n" + text)
    with pytest.raises(CaseError, match=r"\[colour\] unknown key.*allowed: keys of this table: format, version"):
        load_recording(side)
    side.write_text(text + "colour = 'red'\n")  # lands in the last [[curves]] table
    with pytest.raises(CaseError, match=r"\[curves\[0\]\.colour\] unknown key"):
        load_recording(side)


def test_registration_offset_recovered():
    rng = np.random.default_rng(2)
    # a spherical cap (r = 50 mm) on a flat flange: the shape of a formed hemisphere
    u, v = rng.uniform(-90, 90, (2, 20000))
    r = np.hypot(u, v)
    z = np.where(r < 45, np.sqrt(np.maximum(50.0 ** 2 - r ** 2, 0)) - np.sqrt(50.0 ** 2 - 45.0 ** 2), 0.0)
    surface = np.column_stack([u, v, z])
    true = np.array([1.5, -1.0, 0.5])
    pick = rng.choice(len(surface), 400, replace=False)
    scan = surface[pick] + true + rng.normal(0, 0.05, (400, 3))
    reg = register(scan, surface)
    np.testing.assert_allclose(reg.offset_mm, true, atol=0.15)
    assert reg.rms_after_mm < 0.3 < reg.rms_before_mm
    vals = np.arange(len(surface), dtype=float)
    assert np.all(nearest_values(surface[pick[:5]] + true, surface, vals, reg.offset_mm) == vals[pick[:5]])


def _rig_recordings(folder, noise=None, seed=8, conditions=None):
    case = _case("friction_rig", "rig_temperature_sigmoid")
    truth = case["make"]()
    if conditions is not None:
        truth = [dataclasses.replace(o, conditions=conditions(dict(o.conditions))) for o in truth]
    obs = add_noise(truth, 0.03, np.random.default_rng(seed))
    return write_curves(folder / "rig", obs, test="friction_rig", x="speed_mm_s", y="force_N", units=("mm/s", "N"),
                        noise=noise, write_sigma=False)


def test_cli_diagnose_paths_relative_to_the_case_and_noise_estimated(tmp_path, monkeypatch):
    """No [noise] in the sidecar: the level is estimated (said in the verdict), not an exit 2;
    recordings and [output] directory are resolved from the case file's folder."""
    from drape_fenicsx.cli import main

    cdir = tmp_path / "cases"
    _rig_recordings(cdir / "rec")
    case = cdir / "diag.toml"
    case.write_text('[diagnosis]\nname = "t"\ntest = "friction_rig"\nrecordings = "rec"\n[model]\nmu_initial = 0.2\n'
                    '[output]\ndirectory = "out"\n')
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    assert main(["diagnose", str(case)]) == 0
    v = read_strict_json(cdir / "out" / "verdict.json")  # a non-finite value is null, not NaN
    assert v["noise"]["estimated"] is True
    assert v["chosen_mechanisms"][:1] == ["temperature"], v["message"]
    assert (cdir / "out" / "report.html").is_file() and not (elsewhere / "out").exists()
    case.write_text('[diagnosis]\ntest = "friction_rig"\nalpha = 0.5\n')
    assert main(["diagnose", str(case), "--recordings", str(cdir / "rec")]) == 2
    from drape_fenicsx.diagnosis.run import load_diagnose_case

    with pytest.raises(CaseError, match=r"diag\.toml.*diagnosis\.alpha.*0 < alpha <= 0\.2"):
        load_diagnose_case(case)
    case.write_text('[diagnosis]\ntest = "friction_rig"\n[model]\nmu_initial = -1\n')
    with pytest.raises(CaseError, match=r"model\.mu_initial.*0 < mu <= 2"):
        load_diagnose_case(case)


def _diagnose_folder(tmp_path, test, model=""):
    from drape_fenicsx.diagnosis.run import diagnose_file

    case = tmp_path / "diag.toml"
    case.write_text(f'[diagnosis]\ntest = "{test}"\nrecordings = "rec"\n[model]\n{model}\n')
    return diagnose_file(case, output=tmp_path / "out")


def test_misspelt_and_missing_conditions_are_case_errors(tmp_path):
    def misspelt(c):
        c["temperature_degC"] = c.pop("temperature_C")
        return c

    _rig_recordings(tmp_path / "rec", noise={"relative": 0.03}, conditions=misspelt)
    with pytest.raises(CaseError) as e:
        _diagnose_folder(tmp_path, "friction_rig")
    msg = str(e.value)
    assert "rig.toml" in msg and "temperature_degC" in msg and "unknown condition" in msg
    assert "temperature_C" in msg and "pressure_MPa" in msg  # the accepted names
    for f in (tmp_path / "rec").iterdir():
        f.unlink()

    def no_pressure(c):
        c.pop("pressure_MPa")
        return c

    _rig_recordings(tmp_path / "rec", noise={"relative": 0.03}, conditions=no_pressure)
    with pytest.raises(CaseError, match=r"rig\.toml.*conditions\.pressure_MPa.*missing condition"):
        _diagnose_folder(tmp_path, "friction_rig")


def test_bias_geometry_and_cantilever_abscissae_are_checked(tmp_path):
    """A specimen that locks before the recorded displacement, and arc lengths beyond the overhang."""
    d = np.linspace(5.0, 200.0, 20)
    o = Observation("bias:a", d, 2.0 + 0.01 * d, None, {"width_mm": 100.0, "height_mm": 200.0, "speed_mm_s": 1.0})
    write_curves(tmp_path / "rec" / "bias", [o], test="bias_extension", x="displacement_mm", y="force_N",
                 noise={"relative": 0.02})
    with pytest.raises(CaseError, match=r"bias\.toml.*width_mm.*zone A closes completely at"):
        _diagnose_folder(tmp_path, "bias_extension")
    (tmp_path / "rec" / "bias.toml").unlink()
    (tmp_path / "rec" / "bias.csv").unlink()
    s = np.linspace(0.0, 260.0, 20)
    o = Observation("cant:a", s, -0.001 * s ** 2, None, {"overhang_mm": 200.0})
    write_curves(tmp_path / "rec" / "cant", [o], test="cantilever", x="s_mm", y="z_mm", noise={"relative": 0.02})
    with pytest.raises(CaseError, match=r"cant\.toml.*overhang_mm.*arc length from the clamp"):
        _diagnose_folder(tmp_path, "cantilever")


def test_accepted_conditions_documented_in_readme_and_help():
    from drape_fenicsx.cli import DIAGNOSE_HELP
    from drape_fenicsx.diagnosis.run import accepted_conditions

    readme = (Path(__file__).resolve().parents[1] / "drape_fenicsx" / "diagnosis" / "README.md").read_text()
    for test in ("friction_rig", "bias_extension", "cantilever", "forming"):
        for name in accepted_conditions(test):
            assert f"`{name}`" in readme, (test, name)
            assert name in DIAGNOSE_HELP, (test, name)
        assert f'test = "{test}"' in readme  # one complete example per test

@pytest.mark.mpi
def test_forming_observables_two_ranks_match_serial():
    """The FE forming forward model gathers its fields under MPI: 2 ranks = serial (coarse mesh)."""
    from mpi4py import MPI

    from drape_fenicsx.diagnosis.forward_forming import FormingSettings, run_forming

    st = FormingSettings(element_size_mm=20.0, max_stroke_increment_mm=10.0, stroke_fraction=0.5)
    par = run_forming(st, {"mu": 0.2}, 10.0, MPI.COMM_WORLD)
    ser = run_forming(st, {"mu": 0.2}, 10.0, MPI.COMM_SELF)
    np.testing.assert_allclose(par["punch_force_N"][-1], ser["punch_force_N"][-1], rtol=1e-5, atol=1e-6)
    q = np.array([[0.0, 100.0], [100.0, 0.0], [-100.0, -100.0]])
    np.testing.assert_allclose(nearest_values(q, par["drawin_X"][:, :2], par["drawin_mm"]),
                               nearest_values(q, ser["drawin_X"][:, :2], ser["drawin_mm"]), atol=1e-5)
    assert par["cell_centres"].shape == ser["cell_centres"].shape


def test_adequacy_combinations_are_calibrated_and_min_p_is_the_more_powerful():
    """Null residuals of a straight-line fit on four curves: both combinations of the four adequacy
    tests keep their level (alpha = 0.05), Holm's conservatively; a weak smooth misfit (a bump in
    one curve) is found more often by the min-p combination than by Holm's bound."""
    from drape_fenicsx.diagnosis.engine import adequacy

    x = np.linspace(0.0, 1.0, 15)
    obs = [Observation(f"c{k}", x, np.zeros(x.size), np.ones(x.size), conditions={"temperature_C": 20.0 + 20 * k})
           for k in range(4)]
    J = np.zeros((60, 8))  # an offset and a slope per curve
    for k in range(4):
        J[15 * k:15 * k + 15, 2 * k] = 1.0
        J[15 * k:15 * k + 15, 2 * k + 1] = x
    Q = np.linalg.qr(J)[0]
    rng = np.random.default_rng(3)
    bump = np.zeros(60)
    bump[15:30] = 2.2 * np.exp(-0.5 * ((x - 0.5) / 0.08) ** 2)
    reject = {"null": {"holm": 0, "min-p": 0}, "bump": {"holm": 0, "min-p": 0}}
    n = 120
    for i in range(n):
        e = rng.standard_normal(60)
        for case, r in (("null", e), ("bump", e + bump)):
            r = r - Q @ (Q.T @ r)  # the residuals of the least-squares fit
            for rule in ("holm", "min-p"):
                a = adequacy(obs, r, J, alpha=0.05, window=5, n_null=200, seed=i, combine=rule)
                reject[case][rule] += not a["adequate"]
    assert reject["null"]["holm"] <= reject["null"]["min-p"] <= 0.1 * n, reject
    assert reject["bump"]["min-p"] > reject["bump"]["holm"], reject


def test_gp_discrepancy_per_input_kernels_keep_their_level_and_follow_one_variable():
    """Six curves under six temperatures; null residuals of a per-curve offset fit. With kernels
    over each input alone as well as over all together, the GP test keeps its level (its null
    takes the same maximum), and a bump in the abscissa shared by every curve (a resonance at
    one speed: flat across the temperatures) is found more often, by the abscissa-only kernel.
    The speeds span a decade and a half, so they are scaled on a log axis: the bump at the
    middle speed is resolved by the finer length scales."""
    from drape_fenicsx.diagnosis import discrepancy as gp

    v = np.geomspace(0.5, 20.0, 8)
    obs = [Observation(f"c{k}", v, np.zeros(v.size), np.ones(v.size), conditions={"temperature_C": 20.0 + 15 * k})
           for k in range(6)]
    U, names = gp.inputs(obs)
    assert names == ["abscissa", "temperature_C"]
    np.testing.assert_allclose(U[:8, 0], np.linspace(0.0, 1.0, 8), atol=1e-12)  # log-spaced speeds, even on log axis
    J = np.kron(np.eye(6), np.ones((8, 1)))
    Q = np.linalg.qr(J)[0]
    bump = np.tile(1.1 * np.exp(-0.5 * (np.log(v / 3.0) / 0.35) ** 2), 6)
    rng = np.random.default_rng(7)
    n = 150
    reject = {("null", True): 0, ("null", False): 0, ("bump", True): 0, ("bump", False): 0}
    follows_abscissa = 0
    for i in range(n):
        e = rng.standard_normal(48)
        for case, r in (("null", e), ("bump", e + bump)):
            r = r - Q @ (Q.T @ r)
            E = gp.null_residuals(48, J, 200, seed=i)
            for per_input in (True, False):
                out = gp.fit(r, U, J, null=E, per_input=per_input)
                reject[case, per_input] += out["p"] < 0.05
                if case == "bump" and per_input and out["p"] < 0.05:
                    follows_abscissa += out["input_columns"] == [0]
    assert reject["null", True] <= 0.1 * n and reject["null", False] <= 0.1 * n, reject
    assert reject["bump", True] >= reject["bump", False] + 0.1 * n, reject
    assert follows_abscissa >= 0.7 * reject["bump", True], (follows_abscissa, reject)


def test_two_real_twintex_sizes_name_the_specimen_size_mechanism(shared_dir):
    """Twintex bias extension at 150 x 450 and 115 x 230 mm (Cao et al. 2008), both fitted: under
    ideal kinematics the small specimen's force runs away near the closing of zone A, so the
    local score of a clamp slip points the wrong way; the refit screen finds it, and with the
    slip and crossover friction one card describes both sizes within 15 % from 20 to 50 deg."""
    import real_data as R

    dL, FL = R._curve(shared_dir / "data/real/bias_extension_twintex_150x450.csv")
    dS, FS = R._curve(R.SMALL)
    obs = [R._obs("large", dL, FL, 150.0, 450.0), R._obs("small", dS, FS, 115.0, 230.0)]
    d = diagnose(R._model(obs))
    v = d.verdict
    assert "specimen_size" in v["chosen_mechanisms"], v["message"]
    slip = next(s for s in v["rounds"][0]["scores"] if s["key"] == "specimen_slip")
    assert "inadmissible sign" in slip["note"] and slip["p"] < 1e-6, slip
    n = dL.size
    for (dd, FF, W, H, sl) in ((dL, FL, 150.0, 450.0, slice(0, n)), (dS, FS, 115.0, 230.0, slice(n, None))):
        before = R._errors_at_angles(dd, FF, d.predictions["before"][sl], W, H)
        after = R._errors_at_angles(dd, FF, d.predictions["after"][sl], W, H)
        assert max(abs(e) for e in before.values()) > 0.2, before
        assert max(abs(e) for e in after.values()) < 0.15, after
