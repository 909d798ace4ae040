"""Pull-through friction bench with its own friction laws (independent of the library's interface laws).

A strip of length L and width W is pulled between two loaded plates; the pull force is the
friction on both faces, F = 2 L W tau(p, v, T, theta), plus what the bench adds: drag, a
resonance of the drive at one speed, and wear (friction that falls with the sliding distance
accumulated over the test sequence: the recordings are measured in the order given, each
point after ``slide_mm`` of sliding), linear or as a run-in that saturates. ``tau`` is any
function of the contact pressure p (MPa), speed v (mm/s), temperature T (deg C) and the
relative fibre angle theta (deg); the
truths of the proof suite use power-law, sigmoid and saturating shapes that the library does
not have.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drape_fenicsx.diagnosis.recordings import Observation


@dataclass
class Truth:
    tau: object                          # tau(p, v, T, theta) -> MPa
    length_mm: float = 40.0
    width_mm: float = 12.0
    resonance: tuple | None = None       # (speed mm/s, relative width in log v, extra force N)
    wear_per_m: float = 0.0              # relative loss of friction per metre slid
    run_in_mm: float | None = None       # run-in: the loss saturates, wear_per_m * s0 (1 - exp(-s / s0))
    slide_mm: float = 20.0
    shuffle: bool = False                # measure the points in a random order (seeded), not curve by curve
    record_order: bool = False           # the recordings state when each point was measured (run index)


def _wear_loss(truth: Truth, slid_mm: float) -> float:
    """Relative friction loss after ``slid_mm`` of sliding: linear wear, or a run-in that saturates."""
    if truth.run_in_mm is None:
        return truth.wear_per_m * slid_mm * 1e-3
    s0 = truth.run_in_mm
    return truth.wear_per_m * s0 * 1e-3 * (1.0 - np.exp(-slid_mm / s0))


def recordings(truth: Truth, conditions: list[dict], speeds, held_out: tuple = ()) -> list[Observation]:
    """Noise-free curves (force vs speed) for each condition (pressure_MPa, temperature_C, relative_angle_deg)."""
    v = np.asarray(speeds, float)
    A = truth.length_mm * truth.width_mm
    order = [(i, k) for i in range(len(conditions)) for k in range(v.size)]
    if truth.shuffle:
        order = [order[j] for j in np.random.default_rng(12345).permutation(len(order))]
    slid_at = {ik: truth.slide_mm * (n + 1) for n, ik in enumerate(order)}
    out = []
    for i, c in enumerate(conditions):
        p = float(c["pressure_MPa"])
        T = float(c.get("temperature_C", 20.0))
        th = float(c.get("relative_angle_deg", 0.0))
        F = np.empty(v.size)
        for k, vk in enumerate(v):
            F[k] = 2.0 * A * float(truth.tau(p, vk, T, th)) * (1.0 - _wear_loss(truth, slid_at[(i, k)]))
        if truth.resonance is not None:
            v0, width, extra = truth.resonance
            F = F + extra * np.exp(-0.5 * (np.log(v / v0) / width) ** 2)
        run = np.array([slid_at[(i, k)] / truth.slide_mm for k in range(v.size)]) if truth.record_order else None
        out.append(Observation(f"rig:c{i}", v.copy(), F, None, {k: float(x) for k, x in c.items()}, "curve",
                               "force_N", "friction_rig", "speed_mm_s", "pull force [N]", held_out=i in held_out,
                               order=run))
    return out
