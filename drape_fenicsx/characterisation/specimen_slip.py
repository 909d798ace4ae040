"""Yarn slip in and near the clamps of a bias-extension test, as a series compliance.

Why. The ideal pin-joint kinematics turns the crosshead displacement d into the shear angle
of zone A, gamma_A(d) (``bias_extension.ideal_shear_angle``). A real woven specimen loses
part of d to yarns slipping in and near the clamps, where the yarns carry the whole grip
force: the sheared zones then see a smaller displacement than the crosshead. Cao et al.
(2008, Composites A 39, 1037-1053) report that the optical shear angle follows the kinematic
one within 5 deg up to about 30 deg only. A lost displacement of a given size is a larger
share of the zone-A diagonal H - W of a short specimen, so this is the physics that makes a
bias-extension card depend on the specimen size: on the two Twintex curves of that paper
(150 x 450 and 115 x 230 mm), the ideal energy normalisation gives the smaller specimen
0.88 / 0.75 / 0.62 of the shear stress of the larger one at 30 / 40 / 50 deg, and one shear
law plus this slip fits both curves (``benchmarks/diagnosis/RESULTS.md``).

Law. The slip grows with the line load of the clamp, F / W (the tension per yarn):

    d_crosshead = d_specimen + c_w F / W,        c_w >= 0  (mm^2/N),

a compliance per unit clamp width, so one value serves specimens of any width cut from the
same fabric and clamped the same way. The force is continuous through the series element,
so any model of the specimen (the ideal closed form, the FE test) gives the crosshead curve
from its own curve F(d_specimen) exactly, with no change to the specimen model:
``crosshead_displacement`` maps one way, ``force_at_crosshead`` inverts the (monotone) map.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SpecimenSlip:
    """Series slip compliance of the clamps: slip = c_w F / W (mm), c_w in mm^2/N."""

    compliance_mm2_per_N: float = 0.0

    def __post_init__(self):
        if not (np.isfinite(self.compliance_mm2_per_N) and self.compliance_mm2_per_N >= 0):
            raise ValueError(f"slip compliance must be >= 0 mm^2/N (got {self.compliance_mm2_per_N})")

    def slip_mm(self, force_N, width_mm: float):
        return self.compliance_mm2_per_N * np.asarray(force_N, dtype=float) / float(width_mm)

    def crosshead_displacement(self, specimen_mm, force_N, width_mm: float):
        return np.asarray(specimen_mm, dtype=float) + self.slip_mm(force_N, width_mm)


def crosshead_displacement(specimen_mm, force_N, width_mm: float, compliance_mm2_per_N: float):
    """d_crosshead = d_specimen + c_w F / W."""
    return SpecimenSlip(float(compliance_mm2_per_N)).crosshead_displacement(specimen_mm, force_N, width_mm)


def force_at_crosshead(d_crosshead, specimen_mm, force_N, width_mm: float, compliance_mm2_per_N: float):
    """Force at given crosshead displacements from a specimen curve F(d_specimen) (monotone PCHIP).

    The specimen curve must start at (or be extended from) d = 0 and reach at least the
    largest requested crosshead displacement once the slip is added; beyond it the result is
    NaN (the caller asked for more than the specimen curve covers).
    """
    from scipy.interpolate import PchipInterpolator

    ds = np.asarray(specimen_mm, dtype=float)
    F = np.asarray(force_N, dtype=float)
    x = crosshead_displacement(ds, F, width_mm, compliance_mm2_per_N)
    if ds[0] > 0:
        x, F = np.concatenate([[0.0], x]), np.concatenate([[0.0], F])
    keep = np.concatenate([[True], np.diff(x) > 0])  # a strictly increasing abscissa for the interpolant
    out = PchipInterpolator(x[keep], F[keep], extrapolate=False)(np.asarray(d_crosshead, dtype=float))
    return out


def specimen_grid(d_max: float, width_mm: float, height_mm: float, points: int = 241) -> np.ndarray:
    """Specimen displacements 0 < d <= d_max, uniform in the ideal zone-A shear angle.

    Uniform in the angle because the force rises steeply at large angles; d_max is cut just
    short of the displacement that would close zone A.
    """
    from drape_fenicsx.characterisation.bias_extension import ideal_shear_angle, locking_displacement

    D = float(height_mm) - float(width_mm)
    d_top = min(float(d_max), 0.999 * locking_displacement(width_mm, height_mm))
    g = np.linspace(0.0, float(ideal_shear_angle(d_top, width_mm, height_mm)), int(points))[1:]
    d = np.sqrt(2.0) * D * np.cos(0.25 * np.pi - 0.5 * g) - D  # inverse of ideal_shear_angle
    d[-1] = d_top
    return d


def ideal_crosshead_force(d_crosshead, shear_stress, width_mm: float, height_mm: float,
                          compliance_mm2_per_N: float, points: int = 241):
    """Grip force of the ideal pin-joint specimen in series with the clamp slip (N).

    Without slip this is ``bias_extension.ideal_force``. With slip the specimen curve is
    evaluated on ``specimen_grid`` up to the largest crosshead displacement (the specimen
    never moves more than the crosshead) and inverted with ``force_at_crosshead``.
    """
    from drape_fenicsx.characterisation.bias_extension import ideal_force

    d = np.asarray(d_crosshead, dtype=float)
    if compliance_mm2_per_N == 0.0:
        return ideal_force(d, shear_stress, width_mm, height_mm)
    ds = specimen_grid(float(d.max()), width_mm, height_mm, points)
    F = ideal_force(ds, shear_stress, width_mm, height_mm)
    return force_at_crosshead(d, ds, F, width_mm, compliance_mm2_per_N)
