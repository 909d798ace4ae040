"""A single ply: a laminate of one layer on its own flat reference mesh."""

from __future__ import annotations

from drape_fenicsx.laminate import Laminate, Layer, mean_edge_length

__all__ = ["Ply", "mean_edge_length"]


class Ply(Laminate):
    """One ply on its own flat reference mesh (2D, mm): a ``Laminate`` of one layer.

    Args:
        mesh: DOLFINx 2D triangle mesh of the blank (gdim 2).
        material: membrane material (e.g. ``WovenFabric``), optionally with ``bending``.
        thickness: ply thickness (mm).
        fibre_angles_deg: reference directions of the fibre families, degrees from x (one for UD).
        z0: height of the reference mid-surface (mm).
        areal_weight_g_m2: areal weight (g/m^2, textile convention) for gravity.
        facet_tags: optional meshtags on facets (e.g. clamped edges).
    """

    def __init__(self, mesh, material, thickness: float, fibre_angles_deg=(0.0, 90.0), z0: float = 0.0,
                 areal_weight_g_m2: float = 0.0, name: str = "ply", facet_tags=None):
        layer = Layer(name, material, float(thickness), tuple(float(a) for a in fibre_angles_deg),
                      float(areal_weight_g_m2))
        super().__init__(mesh, None, [layer], facet_tags=facet_tags, z_mid=[float(z0)])
