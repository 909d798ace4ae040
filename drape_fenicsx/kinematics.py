"""Kinematics of a ply: a flat reference surface carrying a 3-component P1 displacement.

The reference configuration is the flat blank in the plane z = z0 (2D mesh, coordinates
X = (x, y)); the deformed position is phi = (x, y, z0) + u with u in P1^3. All
quantities below are UFL expressions, cell-wise constant for P1:

* ``F``  3x2 tangent map d(phi)/dX (deformed covariant base vectors as columns),
* ``C``  2x2 metric F^T F, ``E`` Green-Lagrange strain (C - I)/2,
* ``normal`` unit normal g1 x g2 / |g1 x g2|, ``area_ratio`` |g1 x g2| (= J),
* per fibre family i: reference unit direction a_i, deformed vector f_i = F a_i,
  stretch lambda_i = |f_i|, unit deformed direction f_i / lambda_i,
* ``shear_angle`` gamma = theta0 - angle(f_1, f_2): the change of the angle between
  warp and weft (positive when the fibres close up), in radians.

Why P1 with a 2D reference: membrane strains are then constant per triangle, so a single
quadrature point integrates the membrane energy exactly (quadrature degree 0), and the
rotation-free bending model (forms/bending.py) works on the same P1 field.
"""

from __future__ import annotations

import math

import ufl

I32 = ufl.as_matrix([[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]])


def direction_2d(angle_deg: float):
    a = math.radians(angle_deg)
    return (math.cos(a), math.sin(a))


class PlyKinematics:
    """UFL kinematics of one ply.

    Args:
        u: displacement Function (P1, 3 components) on a 2D mesh.
        fibre_dirs: two reference in-plane fibre directions (UFL 2-vectors: Constants or
            DG0 fields), or one for UD materials.
        z0: reference height of the ply mid-surface (mm), float or UFL scalar.
    """

    def __init__(self, u, fibre_dirs, z0=0.0):
        self.u = u
        mesh = u.function_space.mesh
        X = ufl.SpatialCoordinate(mesh)
        self.X3 = ufl.as_vector([X[0], X[1], z0])
        self.position = self.X3 + u
        self.F = I32 + ufl.grad(u)
        self.g1, self.g2 = self.F[:, 0], self.F[:, 1]
        cross = ufl.cross(self.g1, self.g2)
        self.area_ratio = ufl.sqrt(ufl.dot(cross, cross))
        self.normal = cross / self.area_ratio
        self.C = self.F.T * self.F
        self.E = 0.5 * (self.C - ufl.Identity(2))
        self.a = list(fibre_dirs)
        self.f = [self.F * a for a in self.a]
        self.stretch = [ufl.sqrt(ufl.dot(f, f)) for f in self.f]
        self.fibre_direction = [f / lam for f, lam in zip(self.f, self.stretch)]
        if len(self.a) == 2:
            a1, a2 = self.a
            cos0 = ufl.dot(a1, a2)  # reference fibres are unit vectors
            cosd = ufl.dot(self.f[0], self.f[1]) / (self.stretch[0] * self.stretch[1])
            self.theta0 = ufl.acos(cos0)
            self.shear_angle = self.theta0 - ufl.acos(cosd)
        else:
            self.shear_angle = None

    def transverse_direction(self, i: int = 0):
        """Reference in-plane direction perpendicular to fibre family i."""
        a = self.a[i]
        return ufl.as_vector([-a[1], a[0]])

    def transverse_green_lagrange(self, i: int = 0):
        """Green-Lagrange strain normal to fibre i: b.E.b with b perpendicular to a_i.

        The fibre-placement paper section 5.2 uses it as gap (+25 %) / compression (-10 %) indicator.
        """
        b = self.transverse_direction(i)
        return ufl.dot(b, self.E * b)
