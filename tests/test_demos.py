"""Every demo runs, at reduced size (``DRAPE_DEMO_QUICK=1``), on 1 and on 2 ranks, and prints figures
in their expected ranges; the 2-rank figures agree with the 1-rank ones within a stated spread.

Each demo is a subprocess (``mpirun -n 2`` for the parallel run) in a temporary folder, with a timeout,
as DOLFINx's ``python/demo/test.py`` runs its demos. The expected ranges are for the reduced cases; the
spread between 1 and 2 ranks is what a different partition changes (the ply-ply contact pairs the
nodes of each rank in its own order, so stacks differ slightly; single plies agree to round-off).
"""

import json
import math
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest

from test_checkpoint import ENV, REPO, _cmd

NUMBER = r"([-+]?\d+(?:\.\d*)?(?:[eE][-+]?\d+)?)"


def _figures_line(text):
    """max shear / draw-in / punch force of the forming demos' summary line."""
    m = re.search(rf"max shear angle {NUMBER} deg, max draw-in {NUMBER} mm, peak punch force {NUMBER} N", text)
    return {"max_shear_deg": float(m[1]), "draw_in_mm": float(m[2]), "punch_force_N": float(m[3])}


def _segmented(text):
    m = re.search(rf"max shear angle {NUMBER} deg, max draw-in {NUMBER} mm, max penetration / thickness {NUMBER}",
                  text)
    forces = json.loads(re.search(r"peak stamp forces \(N\): (\{.*\})", text)[1].replace("'", '"'))
    order = re.search(r"stamps in order of their start: (.*)", text)[1]
    assert [s.split()[0] for s in order.split(", ")][:3] == ["S1", "S2", "S3"], order  # holders first
    return {"max_shear_deg": float(m[1]), "draw_in_mm": float(m[2]), "penetration": float(m[3]),
            "die_force_N": forces["die"], "holder_force_N": forces["S1"]}


def _interface_states(text):
    rows = [json.loads(line) for line in text.splitlines() if line.startswith('{"variant"')]
    assert [r["variant"] for r in rows] == ["dry", "250 mPas", "160 C", "120 C"]
    assert all(r["status"] == "complete" for r in rows), rows
    by = {r["variant"]: r for r in rows}
    out = {f"{k}_{v.replace(' ', '')}": by[v][k] for v in by for k in ("peak_punch_force_N", "slip_net_max_mm")}
    # friction falls with temperature: less punch force at 160 C than at 120 C
    out["hot_minus_cold_punch_N"] = by["160 C"]["peak_punch_force_N"] - by["120 C"]["peak_punch_force_N"]
    return out


def _zeta(text):
    rows = re.findall(rf"^\s+{NUMBER}\s+{NUMBER}\s+{NUMBER}\s+{NUMBER}\s+{NUMBER}\s+{NUMBER}\s*$", text, re.M)
    zeta = {float(r[0]): float(r[1]) for r in rows}
    assert sorted(zeta) == [0.0, 50.0], rows
    return {"zeta_free": zeta[0.0], "zeta_springs": zeta[50.0], "zeta_drop": zeta[0.0] - zeta[50.0]}


def _diaphragm(text):
    out = {}
    for label, key in (("without foam", "free"), ("with foam   ", "foam")):
        m = re.search(rf"{label}: zeta \[{NUMBER}\s+{NUMBER}\] 1/mm, max shear \[{NUMBER}\s+{NUMBER}\] deg, "
                      rf"bottom ply on the mould {NUMBER} %, bridging gap {NUMBER} mm", text)
        out.update({f"zeta_{key}": float(m[1]), f"shear_{key}": float(m[3]), f"contact_{key}": float(m[5]),
                    f"gap_{key}": float(m[6])})
    return out


def _diagnosis(text):
    """The verdict lines of the friction diagnosis: the concealed rate-dependent friction is named,
    the fit comes down to the noise and the held-out error falls."""
    m = re.search(r"verdict: (\w+); terms added: (.*)", text)
    assert m[1] == "explained" and m[2].split(", ")[0] == "rate_friction", m[0]
    f = re.search(rf"fit RMS/noise {NUMBER} -> {NUMBER}; held-out RMS {NUMBER} -> {NUMBER} N \(ratio {NUMBER}\)", text)
    return {"rms_over_noise_before": float(f[1]), "rms_over_noise_after": float(f[2]), "held_out_ratio": float(f[5])}


def _calibration(text):
    m = re.search(rf"twintex R2 {NUMBER}, binder R2 {NUMBER}, centre - ideal up to 30 deg {NUMBER} deg, "
                  rf"cantilever tip {NUMBER} mm \(elastica {NUMBER} mm\)", text)
    return {"twintex_r2": float(m[1]), "binder_r2": float(m[2]), "centre_minus_ideal_deg": float(m[3]),
            "tip_mm": float(m[4]), "tip_over_elastica": float(m[4]) / float(m[5])}


# demos that need the measured curves of ../shared/data/real (skipped without it)
NEEDS_SHARED_DATA = {"calibrate_real_data.py"}
SHARED_DATA = REPO.parent / "shared" / "data" / "real"

# demo: (parser, expected ranges of the figures, 1 vs 2 ranks spread per figure (absolute, relative))
DEMOS = {
    "double_dome.py": (_figures_line, {"max_shear_deg": (3.0, 7.0), "draw_in_mm": (1.0, 4.0),
                                       "punch_force_N": (2.0, 8.0)},
                       {"max_shear_deg": (0.5, 0), "draw_in_mm": (0.3, 0), "punch_force_N": (0, 0.15)}),
    "double_dome_explicit.py": (_figures_line, {"max_shear_deg": (1.0, 7.0), "draw_in_mm": (0.3, 4.0),
                                                "punch_force_N": (0.5, 8.0)},
                                {"max_shear_deg": (0.5, 0), "draw_in_mm": (0.3, 0), "punch_force_N": (0, 0.2)}),
    "hemisphere.py": (_figures_line, {"max_shear_deg": (2.0, 6.0), "draw_in_mm": (1.0, 3.0),
                                      "punch_force_N": (4.0, 10.0)},
                      {"max_shear_deg": (0.05, 0), "draw_in_mm": (0.05, 0), "punch_force_N": (0, 0.01)}),
    "segmented_stamps.py": (_segmented, {"max_shear_deg": (0.1, 2.0), "draw_in_mm": (0.0, 1.0),
                                         "penetration": (0.0, 0.05), "die_force_N": (1.0, 6.0),
                                         "holder_force_N": (0.5, 3.0)},
                            {"max_shear_deg": (0.2, 0), "draw_in_mm": (0.1, 0), "penetration": (0.01, 0),
                             "die_force_N": (0, 0.1), "holder_force_N": (0, 0.1)}),
    "interface_states.py": (_interface_states, {"peak_punch_force_N_dry": (4.0, 10.0),
                                                "slip_net_max_mm_dry": (0.05, 0.5),
                                                "hot_minus_cold_punch_N": (-5.0, -0.1)},
                            {"peak_punch_force_N_dry": (0, 0.05), "slip_net_max_mm_dry": (0.02, 0)}),
    "zeta_sweep.py": (_zeta, {"zeta_free": (0.005, 0.03), "zeta_springs": (0.002, 0.03), "zeta_drop": (0.001, 0.02)},
                      {"zeta_free": (0, 1e-6), "zeta_springs": (0, 1e-6)}),  # one run per rank: the same arithmetic
    "diaphragm_forming.py": (_diaphragm, {"zeta_free": (0.002, 0.05), "zeta_foam": (0.002, 0.05),
                                          "contact_free": (50.0, 100.0), "contact_foam": (50.0, 100.0),
                                          "gap_free": (0.0, 2.0), "gap_foam": (0.0, 2.0)},
                             {"zeta_free": (0, 1e-6), "zeta_foam": (0, 1e-6)}),
    # Cao et al. (2008): the central zone follows the pin-joint angle within 5 deg up to 30 deg
    "calibrate_real_data.py": (_calibration, {"twintex_r2": (0.9995, 1.0), "binder_r2": (0.999, 1.0),
                                              "centre_minus_ideal_deg": (0.0, 5.0), "tip_mm": (95.0, 110.0),
                                              "tip_over_elastica": (0.97, 1.05)},
                               {"twintex_r2": (1e-6, 0), "binder_r2": (1e-9, 0), "tip_mm": (0.05, 0)}),
    "diagnose_friction.py": (_diagnosis, {"rms_over_noise_before": (1.5, 5.0), "rms_over_noise_after": (0.5, 1.2),
                                          "held_out_ratio": (0.0, 0.7)},
                             {"rms_over_noise_after": (0, 1e-6)}),  # the same data and arithmetic on every rank
}


def _run(demo: str, ranks: int, cwd: Path, timeout: float = 900) -> str:
    p = subprocess.run(_cmd(ranks, str(REPO / "demos" / demo)), cwd=cwd, env=dict(ENV, DRAPE_DEMO_QUICK="1"),
                       capture_output=True, text=True, timeout=timeout, start_new_session=True)
    assert p.returncode == 0, f"{demo} on {ranks} rank(s) failed:\n{p.stdout[-3000:]}\n{p.stderr[-3000:]}"
    return p.stdout


@pytest.mark.parametrize("demo", sorted(DEMOS))
def test_demo_on_one_and_two_ranks(demo, tmp_path):
    if demo in NEEDS_SHARED_DATA and not SHARED_DATA.is_dir():
        pytest.skip(f"{SHARED_DATA} is not available")
    parse, ranges, spread = DEMOS[demo]
    figures = {}
    for ranks in (1, 2):
        out = tmp_path / f"ranks{ranks}"
        out.mkdir()
        figures[ranks] = parse(_run(demo, ranks, out))
        for key, (lo, hi) in ranges.items():
            value = figures[ranks][key]
            assert math.isfinite(value) and lo <= value <= hi, (demo, ranks, key, value, (lo, hi))
    print(f"{demo}: 1 rank {figures[1]}, 2 ranks {figures[2]}")
    for key, (abs_tol, rel_tol) in spread.items():
        a, b = figures[1][key], figures[2][key]
        assert abs(a - b) <= abs_tol + rel_tol * abs(a), (demo, key, a, b)


def _calibrate(case: str, ranks: int, out: Path) -> dict:
    cmd = _cmd(ranks, "-m", "drape_fenicsx", "calibrate", str(REPO / "demos" / case), "-o", str(out), "--quiet")
    p = subprocess.run(cmd, cwd=out.parent, env=ENV, capture_output=True, text=True, timeout=600,
                       start_new_session=True)
    assert p.returncode == 0, f"{case} on {ranks} rank(s) failed:\n{p.stdout[-3000:]}\n{p.stderr[-3000:]}"
    assert (out / "card.toml").is_file() and (out / "fit.png").is_file()
    return json.loads((out / "report.json").read_text())["result"]


# calibration case: lowest R^2 accepted per dataset (measured: 0.99992; 0.99957 and 0.99790)
CALIBRATION_CASES = {"calibration_twintex_bias.toml": 0.9995, "calibration_twintex_two_sizes.toml": 0.995}


@pytest.mark.parametrize("case", sorted(CALIBRATION_CASES))
def test_calibration_demo_case_on_one_and_two_ranks(case, tmp_path):
    """The calibration case files of ``demos/`` (FE bias-extension test in the loop, sample data of
    ``demos/data``) fit their curves, and 2 ranks (FE Jacobian columns in parallel) give the 1-rank
    fit: the well-determined parameters to 1e-6 (plus 1e-3 of their standard error) and the
    curves' RMS to 1 %. A parameter reported as uncertain (standard error above its value on
    either run) is not determined by the data: the 56 deg knot of the two-size fit (std 64 N/mm
    on 1 rank, 1.5e4 on 2) sits on a flat valley of the closed-form fit, where round-off (of the
    partition, and of MUMPS run to run on 2 ranks) decides its value (0.27 and 13.6 N/mm seen,
    the curves' RMS then 0.7 % apart); it is not compared."""
    res = {ranks: _calibrate(case, ranks, tmp_path / f"ranks{ranks}") for ranks in (1, 2)}
    for ranks, r in res.items():
        for d in r["datasets"]:
            assert d["r2"] > CALIBRATION_CASES[case], (case, ranks, d["name"], d["r2"])
    for d1, d2 in zip(res[1]["datasets"], res[2]["datasets"]):
        assert d2["rms"] == pytest.approx(d1["rms"], rel=1e-2), (d1["name"], d1["rms"], d2["rms"])
    (p1, s1), (p2, s2) = ((np.array([p[k] for p in res[r]["parameters"]]) for k in ("value", "std")) for r in (1, 2))
    uncertain = ~np.isfinite(s1) | ~np.isfinite(s2) | (s1 > np.abs(p1)) | (s2 > np.abs(p2))
    assert uncertain.sum() <= 2, (case, p1, s1)   # the rest of the card is determined
    tol = 1e-6 * np.abs(p1) + 1e-3 * s1 + 1e-12
    assert np.all((np.abs(p2 - p1) <= tol) | uncertain), (case, p1, p2, tol)


def test_every_demo_script_is_run_by_these_tests():
    assert sorted(p.name for p in (REPO / "demos").glob("*.py")) == sorted(DEMOS)
