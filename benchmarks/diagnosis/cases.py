"""The cases of the diagnosis proof suite: truth, design, what a right answer is.

Every case names its test, a category and the mechanisms a right verdict names:

* ``null``: nothing concealed (the truth is in the baseline family); right = "no discrepancy";
* ``shape``: one concealed effect of a library mechanism with a law of another shape than the
  library's; right = that mechanism first (top-1), or in the reported set (correct set);
* ``artefact``: a test artefact the library has (a load-cell tare, friction drift over a recorded
  test sequence); right = that mechanism;
* ``two``: two concealed effects at once; right = both named (as findings or in their sets);
* ``outside``: an effect no library term expresses (a load-cell drift within a test, wear over
  a test sequence whose order is not recorded, a resonance, a buckling dip, a
  natural curl, a clamp rotation the user declared absent); right = "unexplained" or "partly
  explained";
* ``aliased``: an error in a stated input that these recordings cannot reveal (a forgotten
  weight, a wrong contact area); right = no finding, and the input reported as not detectable;
* ``confounded``: an effect outside the library that the design confounds with library
  mechanisms (wear of the rig in the order of the test conditions, which follows pressure,
  temperature and orientation); reported on its own, as a known limit of such a design.

Designs differ between cases (pressures and temperatures of the rig; speeds, temperatures and
specimen sizes of the bias extension; overhangs and temperatures of the cantilever). The last
condition of every design is held out (a prediction the refit is judged on).
"""

from __future__ import annotations

import math

import numpy as np

from twin_generators import bench, chain, pin_joint

SPEEDS = np.array([0.5, 1.0, 2.0, 5.0, 10.0, 20.0])
RIG_DESIGN = [dict(pressure_MPa=0.05, temperature_C=20.0), dict(pressure_MPa=0.1, temperature_C=20.0),
              dict(pressure_MPa=0.2, temperature_C=20.0), dict(pressure_MPa=0.1, temperature_C=60.0),
              dict(pressure_MPa=0.1, temperature_C=100.0),
              dict(pressure_MPa=0.1, temperature_C=20.0, relative_angle_deg=45.0),
              dict(pressure_MPa=0.3, temperature_C=80.0, relative_angle_deg=22.5)]          # held out
RIG_HIGH_P = [dict(pressure_MPa=0.2, temperature_C=20.0), dict(pressure_MPa=0.5, temperature_C=20.0),
              dict(pressure_MPa=1.0, temperature_C=20.0), dict(pressure_MPa=0.5, temperature_C=40.0),
              dict(pressure_MPa=0.7, temperature_C=30.0)]                                     # held out
BIAS_DESIGN = [dict(width_mm=150.0, height_mm=450.0, speed_mm_s=1.0, temperature_C=20.0),
               dict(width_mm=150.0, height_mm=450.0, speed_mm_s=10.0, temperature_C=40.0),
               dict(width_mm=150.0, height_mm=450.0, speed_mm_s=30.0, temperature_C=20.0),
               dict(width_mm=150.0, height_mm=450.0, speed_mm_s=60.0, temperature_C=30.0)]   # held out
BIAS_SIZES = [dict(width_mm=150.0, height_mm=450.0, speed_mm_s=1.0, temperature_C=20.0),
              dict(width_mm=100.0, height_mm=300.0, speed_mm_s=1.0, temperature_C=20.0),
              dict(width_mm=100.0, height_mm=200.0, speed_mm_s=1.0, temperature_C=20.0),
              dict(width_mm=115.0, height_mm=230.0, speed_mm_s=1.0, temperature_C=20.0)]     # held out
CANT_DESIGN = [dict(overhang_mm=200.0, temperature_C=20.0), dict(overhang_mm=250.0, temperature_C=50.0),
               dict(overhang_mm=150.0, temperature_C=80.0), dict(overhang_mm=230.0, temperature_C=95.0)]  # held out
CANT_OVERHANGS = [dict(overhang_mm=100.0, temperature_C=20.0), dict(overhang_mm=160.0, temperature_C=20.0),
                  dict(overhang_mm=300.0, temperature_C=20.0), dict(overhang_mm=220.0, temperature_C=20.0)]


def _held(design):
    return (len(design) - 1,)


# ----------------------------------------------------------------------------- friction rig
def _mu_coulomb(p, v, T, th):
    return 0.25 * p


def rig(tau, design=RIG_DESIGN, **kw):
    def make():
        return bench.recordings(bench.Truth(tau, **kw), design, SPEEDS, held_out=_held(design))
    return make


def rig_area_error():
    """The strip was 10 % narrower than stated: an error the Coulomb coefficient absorbs."""
    return bench.recordings(bench.Truth(_mu_coulomb, width_mm=12.0 * 0.9), RIG_DESIGN, SPEEDS, held_out=_held(RIG_DESIGN))


def _temp_sigmoid(T):
    return -0.06 * 0.5 * (1.0 + math.tanh((T - 70.0) / 15.0))


FRICTION = [
    dict(id="rig_null", category="null", make=rig(_mu_coulomb)),
    dict(id="rig_rate_power_law", category="shape", truth={"rate"},
         make=rig(lambda p, v, T, th: 0.25 * p + 6e-4 * v ** 0.6)),
    dict(id="rig_stribeck_decreasing", category="shape", truth={"rate"},
         make=rig(lambda p, v, T, th: (0.25 + 0.06 * math.exp(-v / 2.0)) * p)),
    dict(id="rig_pressure_power_law", category="shape", truth={"pressure"},
         make=rig(lambda p, v, T, th: 0.28 * (p / 0.1) ** (-0.2) * p)),
    dict(id="rig_temperature_sigmoid", category="shape", truth={"temperature"},
         make=rig(lambda p, v, T, th: (0.25 + _temp_sigmoid(T)) * p)),
    dict(id="rig_adhesion_saturating", category="shape", truth={"adhesion"},
         make=rig(lambda p, v, T, th: 0.25 * p + 1.5e-3 * (1.0 - math.exp(-p / 0.02)))),
    dict(id="rig_orientation_abs", category="shape", truth={"orientation"},
         make=rig(lambda p, v, T, th: 0.25 * p * (1.0 - 0.3 * abs(math.sin(2.0 * math.radians(th)))))),
    dict(id="rig_two_rate_temperature", category="two", truth={"rate", "temperature"},
         make=rig(lambda p, v, T, th: (0.25 + _temp_sigmoid(T)) * p + 6e-4 * v ** 0.6)),
    dict(id="rig_high_pressure_rate", category="shape", truth={"rate"}, design="pressures 0.2-1 MPa",
         make=rig(lambda p, v, T, th: 0.25 * p + 3e-3 * v ** 0.5, design=RIG_HIGH_P)),
    dict(id="rig_resonance", category="outside",
         make=rig(_mu_coulomb, resonance=(5.0, 0.25, 1.5))),
    dict(id="rig_wear_random_order", category="outside", make=rig(_mu_coulomb, wear_per_m=0.12, shuffle=True)),
    # with the run index recorded, wear is a library mechanism (drift over the test sequence, a test
    # artefact whose law is linear in the order); the truth is a run-in that saturates
    dict(id="rig_run_in_random_order_recorded", category="artefact", truth={"sequence"}, design="run index recorded",
         make=rig(_mu_coulomb, wear_per_m=0.4, run_in_mm=250.0, shuffle=True, record_order=True)),
    dict(id="rig_wear_in_test_order", category="confounded", make=rig(_mu_coulomb, wear_per_m=0.12)),
    dict(id="rig_area_error", category="aliased", input="area_scale", make=rig_area_error),
]


# ----------------------------------------------------------------------------- bias extension
def _tau0(g):
    return 0.012 * g + 0.03 * g ** 3


def bias(design=BIAS_DESIGN, tau=_tau0, **kw):
    def make():
        return pin_joint.recordings(pin_joint.Truth(tau, **kw), design, held_out=_held(design))
    return make


BIAS = [
    dict(id="bias_null", category="null", make=bias()),
    dict(id="bias_exponential_jamming", category="shape", truth={"large_shear"},
         make=bias(tau=lambda g: _tau0(g) + 0.002 * np.maximum(np.exp((g - 0.7) / 0.12) - 1.0, 0.0))),
    dict(id="bias_power7_stiffening", category="shape", truth={"large_shear"},
         make=bias(tau=lambda g: _tau0(g) + 0.02 * g ** 7)),
    dict(id="bias_crossover_linear_saturating", category="shape", truth={"small_shear"},
         make=bias(tau=lambda g: _tau0(g) + 0.002 * np.minimum(np.abs(g) / 0.05, 1.0))),
    dict(id="bias_viscous_power_law", category="shape", truth={"shear_rate"},
         make=bias(viscous=lambda gd: 2e-3 * np.sqrt(np.abs(gd)))),
    dict(id="bias_temperature_exponential", category="shape", truth={"temperature"},
         make=bias(temperature_factor=lambda T: math.exp(-0.012 * (T - 20.0)))),
    dict(id="bias_clamp_slip_saturating", category="shape", truth={"specimen_size"}, design="three sizes",
         make=bias(design=BIAS_SIZES, slip=lambda q: 8.0 * (1.0 - np.exp(-q / 0.05)))),
    dict(id="bias_zone_boundary_bending", category="shape", truth={"specimen_size"}, design="three sizes",
         make=bias(design=BIAS_SIZES, boundary_energy_N=0.4)),
    dict(id="bias_tare_error", category="artefact", truth={"offset"}, make=bias(offset_N=0.15)),
    dict(id="bias_two_jamming_tare", category="two", truth={"large_shear", "offset"},
         make=bias(tau=lambda g: _tau0(g) + 0.002 * np.maximum(np.exp((g - 0.7) / 0.12) - 1.0, 0.0), offset_N=0.15)),
    dict(id="bias_sizes_null", category="null", design="three sizes", make=bias(design=BIAS_SIZES)),
    dict(id="bias_load_cell_drift", category="outside", make=bias(drift_N_per_s=0.004)),
    dict(id="bias_buckling_dip", category="outside", make=bias(dip=(45.0, 4.0, 0.3))),
]


# ----------------------------------------------------------------------------- cantilever
def _lin(D):
    return lambda k, T: D * k


def _soft_tanh(k, T, D=50.0, kc=1.5e-3):
    return D * (0.4 * k + 0.6 * kc * np.tanh(k / kc))


def cant(moment, design=CANT_DESIGN, stated_weight=None, **kw):
    def make():
        return chain.recordings(chain.Truth(moment, **kw), design, held_out=_held(design),
                                stated_areal_weight=stated_weight)
    return make


CANTILEVER = [
    dict(id="cant_null", category="null", make=cant(_lin(50.0))),
    dict(id="cant_softening_tanh", category="shape", truth={"bending_curvature"}, make=cant(_soft_tanh)),
    dict(id="cant_temperature_linear", category="shape", truth={"temperature"},
         make=cant(lambda k, T: 50.0 * (1.0 - 0.006 * (T - 20.0)) * k)),
    dict(id="cant_two_softening_temperature", category="two", truth={"bending_curvature", "temperature"},
         make=cant(lambda k, T: (1.0 - 0.006 * (T - 20.0)) * _soft_tanh(k, T))),
    dict(id="cant_overhangs_softening", category="shape", truth={"bending_curvature"}, design="overhangs 100-300 mm",
         make=cant(_soft_tanh, design=CANT_OVERHANGS)),
    dict(id="cant_natural_curl", category="outside", make=cant(_lin(50.0), curl_per_mm=-4e-4)),
    dict(id="cant_clamp_rotation_not_declared", category="outside", make=cant(_lin(50.0), clamp_rad_per_Nmm=0.3)),
    dict(id="cant_clamp_rotation_consented", category="artefact", truth={"clamp"}, consent=("clamp_rotation",),
         make=cant(_lin(50.0), clamp_rad_per_Nmm=0.3)),
    dict(id="cant_forgotten_weight", category="aliased", input="areal_weight_scale",
         make=cant(_lin(50.0), areal_weight_g_m2=900.0, stated_weight=743.0)),
]

ALL = {"friction_rig": FRICTION, "bias_extension": BIAS, "cantilever": CANTILEVER}


def forward(test, observations, case):
    """The diagnosing forward model of a case (defaults of the model, no knowledge of the truth)."""
    from drape_fenicsx.diagnosis.forward_bias import BiasExtensionIdealModel
    from drape_fenicsx.diagnosis.forward_cantilever import CantileverModel
    from drape_fenicsx.diagnosis.forward_friction import FrictionRigModel

    if test == "friction_rig":
        return FrictionRigModel(observations)
    if test == "bias_extension":
        return BiasExtensionIdealModel(observations)
    return CantileverModel(observations, D_initial=30.0, consent=case.get("consent", ()))
