"""Shear angle along straight lines of the flat blank: what an optical measurement along the
symmetry lines of a formed part gives (and how two runs are compared along them).

    profiles = shear_along_lines(model, {"x=0": ((0, -120), (0, 120)), "y=0": ((-195, 0), (195, 0))})
    # on rank 0: {"x=0": {"s_mm": ..., "ply1_0": shear deg, ...}, ...}; None elsewhere

A line is given by two end points in the flat reference (mm); it is sampled at ``spacing_mm``
and every sample takes the shear of the triangle of each ply that contains it in the
reference (the material point that started there: lines of material points, as painted on a
blank before forming). Samples outside a ply are NaN.
"""

from __future__ import annotations

import numpy as np


def shear_along_lines(model, lines: dict, spacing_mm: float = 2.0, root: int = 0):
    """{line name: {"s_mm": arc length, ply name: shear angle (deg) per sample}} on ``root``
    (collective; None on the other ranks)."""
    from matplotlib.tri import Triangulation

    from drape_fenicsx.postprocess.fields import shear_angle
    from drape_fenicsx.postprocess.gather import cell_values, gather_stack

    stack = gather_stack(model, cell_fields={"shear": cell_values(shear_angle(model))}, root=root)
    if stack is None:
        return None
    out = {}
    plies = stack.plies()
    for name, (a, b) in lines.items():
        a, b = np.asarray(a, float), np.asarray(b, float)
        n = max(int(np.ceil(np.linalg.norm(b - a) / spacing_mm)), 1) + 1
        t = np.linspace(0.0, 1.0, n)
        pts = a + t[:, None] * (b - a)
        prof = {"s_mm": t * np.linalg.norm(b - a)}
        for ply in plies:
            tri = Triangulation(ply.reference[:, 0], ply.reference[:, 1], ply.triangles)
            k = tri.get_trifinder()(pts[:, 0], pts[:, 1])
            vals = np.full(n, np.nan)
            vals[k >= 0] = ply.cell_data["shear"][k[k >= 0]]
            prof[ply.name] = vals
        out[name] = prof
    return out


def rms_difference(a: dict, b: dict) -> float:
    """RMS (deg) of the shear difference of two ``shear_along_lines`` results over every line,
    ply and sample that both contain."""
    d = []
    for line, pa in a.items():
        pb = b[line]
        for ply, va in pa.items():
            if ply == "s_mm":
                continue
            diff = np.asarray(va) - np.asarray(pb[ply])
            d.append(diff[np.isfinite(diff)])
    d = np.concatenate(d) if d else np.zeros(0)
    return float(np.sqrt(np.mean(d**2))) if d.size else float("nan")
