"""Every material card ``drape calibrate`` writes is accepted by ``drape check`` and ``drape run``.

One calibration per law the command can fit (shear table and shear polynomial from a bias-extension
curve, the softening bending law from a moment-curvature curve with and without a base card), each on
a small synthetic curve; its card is pasted into the hemisphere case (coarse, a few mm of stroke) as
the ply's material, and the case is checked and run through the CLI.
"""

import numpy as np
import pytest

from conftest import demo_case
from drape_fenicsx.calibration.laws import ShearPolynomial, SofteningBendingLaw
from drape_fenicsx.calibration.models import IdealBiasExtensionModel
from test_checkpoint import case_text

BASE_CARD = """
[materials.fabric]
type = "woven"
tension_warp = { stiffness_N_per_mm = 2000.0, compression_factor = 0.01 }
tension_weft = { stiffness_N_per_mm = 2000.0, compression_factor = 0.01 }
[materials.fabric.shear]
polynomial_N_per_mm = [0.012, 0.0, 0.03]
[materials.fabric.bending]
D1_Nmm = 5.0
D2_Nmm = 5.0
"""


def _bias_curve(path):
    d = np.linspace(2.0, 20.0, 8)
    F = IdealBiasExtensionModel(ShearPolynomial((1, 3)), 40.0, 120.0, d)(np.array([0.03, 0.08]))
    np.savetxt(path, np.column_stack([d, F]), delimiter=",", header="d_mm,F_N", comments="")


def _bending_curve(path):
    k = np.linspace(0.0, 0.02, 30)
    np.savetxt(path, np.column_stack([k, SofteningBendingLaw.moment(np.array([100.0, 5.0, 2e-3, 4.0]), k)]),
               delimiter=",", header="kappa_per_mm,M_Nmm_per_mm", comments="")


BIAS = ('[test]\ntype = "bias_extension"\nmaterial = "fabric"\nwidth_mm = 40.0\nheight_mm = 120.0\n'
        'element_size_mm = 10.0\nincrements = 4\n[data]\nx_column = "d_mm"\ny_column = "F_N"\n')
BENDING = '[test]\ntype = "moment_curvature"\n{material}[data]\nx_column = "kappa_per_mm"\ny_column = "M_Nmm_per_mm"\n'
FITS = {
    "shear_table": (BIAS + '[fit]\nlaw = "shear_table"\nangles_deg = [10.0, 25.0, 40.0]\n'
                    'initial_N_per_mm = [0.005, 0.02, 0.05]\nmax_evaluations = 3\n' + BASE_CARD, _bias_curve),
    "shear_polynomial": (BIAS + '[fit]\nlaw = "shear_polynomial"\nexponents = [1, 3]\n'
                         'initial_N_per_mm = [0.02, 0.05]\nmax_evaluations = 3\n' + BASE_CARD, _bias_curve),
    "softening_bending": (BENDING.format(material='material = "fabric"\n') + '[fit]\nlaw = "softening_bending"\n'
                          + BASE_CARD, _bending_curve),
    "softening_bending_no_base": (BENDING.format(material="") + '[fit]\nlaw = "softening_bending"\n', _bending_curve),
}


@pytest.mark.parametrize("law", sorted(FITS))
def test_calibrated_card_runs(tmp_path, law):
    import tomllib

    from drape_fenicsx.cli import main

    text, curve = FITS[law]
    (tmp_path / "fit.toml").write_text(f'name = "{law}"\n' + text)
    curve(tmp_path / "curve.csv")
    out = tmp_path / "calibration"
    assert main(["calibrate", str(tmp_path / "fit.toml"), "--data", str(tmp_path / "curve.csv"), "-o", str(out)]) == 0
    card_text = (out / "card.toml").read_text()
    (name,) = tomllib.loads(card_text)["materials"]
    # the card exactly as written, appended to a coarse, short hemisphere case whose ply uses it
    case = demo_case({"mesh.element_size_mm": 25.0, "process.stroke_mm": 3.0, "tools.punch.motion.travel_mm": 3.0,
                      "output": {"directory": str(tmp_path / "run"), "png": False, "vtx": False}})
    text = case_text(case).replace('material = "twintex"', f'material = "{name}"') + "\n" + card_text
    path = tmp_path / "case.toml"
    path.write_text(text)
    from drape_fenicsx.case import load_case

    kind = type(load_case(path).materials[name]).__name__
    assert kind == ("WovenNonlinearBendingSpec" if "bending" in law else "WovenSpec"), kind
    assert main(["check", str(path)]) == 0
    assert main(["run", str(path), "--no-progress"]) == 0
