"""The residual R(u) of a ``FormingModel`` evaluated term by term for the explicit driver.

Every term keeps its definition in UFL (``drape_fenicsx.forms``); what changes is how it is
evaluated:

| term | evaluation |
| --- | --- |
| membrane (+ viscosity, rate terms) | its own UFL residual, assembled by DOLFINx (1-point FFCx kernel) |
| tool contact and friction | the UFL traction at candidate nodes only (``NodalExpression``) |
| bending | numpy/numba on the edges (``explicit/bending.py``), the same discrete energy |
| ply-ply contact | the UFL slave traction at paired slave nodes (``explicit/ply_contact.py``) |
| damping, stage hold springs | nodal formulas of the vertex-rule terms (exact) |
| gravity | assembled once (it does not depend on u) |
| follower pressure, process add-ons | their own UFL residual, assembled by DOLFINx |

``tests/test_explicit_forces.py`` checks every term against the assembled UFL residual of
the implicit model on a deformed state, to round-off. The inertia term of the implicit
model (backward Euler) is not a force here: the explicit driver integrates the mass itself.
"""

from __future__ import annotations

import numpy as np
import ufl
from dolfinx import fem

from drape_fenicsx.explicit.assembled import AssembledTerm
from drape_fenicsx.explicit.bending import NumpyBending
from drape_fenicsx.explicit.layout import NodalLayout
from drape_fenicsx.explicit.ply_contact import ExplicitPlyContact
from drape_fenicsx.explicit.tool_contact import ExplicitToolContact
from drape_fenicsx.forms import body
from drape_fenicsx.forms.membrane import membrane_energy, viscous_rate_potential
from drape_fenicsx.forms.quadrature import dx_linear, dx_vertex


def membrane_residuals(model):
    """UFL residuals of the membrane of every section: (elastic energy, viscous and rate terms
    or None); their sum is the membrane part of the implicit residual."""
    ply, kin = model.ply, model.ply.kin
    elastic = ufl.derivative(sum(membrane_energy(kin, mat) * dxs for mat, dxs in model.sections), ply.u, model.v)
    rate = None
    for mat, dxs in model.sections:
        if getattr(mat, "viscosity", 0.0) > 0:
            term = ufl.derivative(viscous_rate_potential(kin, ply.kin_prev.E, mat.viscosity, model.dt) * dxs,
                                  ply.u, model.v)
            rate = term if rate is None else rate + term
        rate_residual = getattr(mat, "rate_residual", None)
        term = rate_residual(kin, ply.kin_prev, model.dt, model.v) if rate_residual is not None else None
        if term is not None:
            rate = term * dxs if rate is None else rate + term * dxs
    return elastic, rate


class ExplicitForces:
    """R(u) of ``model`` as a nodal array (n_local, 3); see the module docstring.

    The state it reads is the model's: ``ply.u`` (u_n), ``ply.u_prev`` (u_{n-1}), ``model.dt``
    (the last step, for slip rates and velocities), each tool's ``s`` / ``s_prev``.
    """

    def __init__(self, model, areal_density, contact_damping_ratio=0.0, screening_margin_mm=0.25,
                 repair_fraction=0.1):
        self.model = model
        ply = model.ply
        if getattr(model, "extras", ()):
            raise NotImplementedError("process add-ons (extras) are not yet supported by the explicit driver")
        if getattr(model, "clamp_tag", None) is not None:
            raise NotImplementedError("clamped edges (bending clamp) are not supported by the explicit driver")
        self.layout = lay = NodalLayout(ply.V, model.jit_options)
        self.X = ply.reference_points()
        elastic, rate = membrane_residuals(model)
        self.membrane = AssembledTerm("membrane", elastic, model.jit_options)
        # terms that are assembled but do not store elastic energy: viscosity, rate terms, pressure
        self.body_terms = [] if rate is None else [AssembledTerm("membrane_rate", rate, model.jit_options)]
        thickness = ply.thickness.x.array if isinstance(ply.thickness, fem.Function) else ply.thickness
        self.tools = [ExplicitToolContact(tt, lay, thickness, margin_mm=screening_margin_mm,
                                          damping_ratio=contact_damping_ratio, areal_density=areal_density)
                      for tt in model.tool_terms]
        self.bending = None
        if model.bending is not None:
            b = model.bending
            self.bending = NumpyBending(lay, b.law, b.D, self.X)
        self.ply_contact = None
        if model.ply_contact is not None:
            self.ply_contact = ExplicitPlyContact(model.ply_contact, lay, repair_fraction=repair_fraction)
        self.gravity = None
        if model.gravity is not None:
            g = fem.assemble_vector(fem.form(ufl.derivative(
                body.gravity_potential(ply.u, ply.areal_mass, model.gravity) * dx_linear(ply.mesh), ply.u, model.v),
                jit_options=model.jit_options))
            self.gravity = g.array.reshape(-1, 3).copy()  # ghost rows hold partial sums
        if model.pressure is not None:
            self.body_terms.append(AssembledTerm("pressure", body.follower_pressure_residual(
                ply.kin, model.pressure, model.v) * dx_linear(ply.mesh), model.jit_options))
        self.hold_stiffness = model.auto_penalty(1.0) if model.activity is not None else None
        self.R = np.zeros((lay.n_owned, 3))
        self._element = np.zeros((lay.n_local, 3))
        # residual of each group of terms at the last evaluation, owned rows
        self.parts = {g: np.zeros((lay.n_owned, 3)) for g in self.GROUPS}

    # ------------------------------------------------------------------ evaluation
    GROUPS = ("elastic", "body", "damping", "tools", "ply_contact")

    def positions(self) -> np.ndarray:
        return self.X + self.model.ply.u.x.array.reshape(-1, 3)

    def evaluate(self, velocity=None) -> np.ndarray:
        """Residual at the model's state; owned rows complete (ghost contributions added).

        Each group's part is kept in ``self.parts`` (owned rows) for the work bookkeeping:
        elastic (membrane energy, bending), body (gravity, follower pressure, viscous and
        rate terms of the membrane, stage hold springs), damping, tools, ply_contact.
        velocity: nodal velocity for the contact damping (n_local, 3) or None.
        """
        m, lay = self.model, self.layout
        n = lay.n_owned
        P = self.parts
        for a in P.values():
            a[:] = 0.0
        u = m.ply.u.x.array.reshape(-1, 3)
        x = self.X + u
        E = self._element
        E[:] = 0.0
        self.membrane.add_residual(E)
        if self.bending is not None:
            self.bending.update(x)
            self.bending.add_force(E)
        lay.add_ghosts_to_owners(E)
        P["elastic"][:] = E[:n]
        if self.body_terms:
            E[:] = 0.0
            for term in self.body_terms:
                term.add_residual(E)
            lay.add_ghosts_to_owners(E)
            P["body"][:] = E[:n]
        if self.gravity is not None:
            P["body"] += self.gravity[:n]
        if self.hold_stiffness is not None:
            a = m.activity.x.array[:n]
            P["body"] += self.hold_stiffness * ((1.0 - a) * lay.lumped_area[:n])[:, None] * u[:n]
        dt = float(m.dt.value)
        if m.damping > 0:
            up = m.ply.u_prev.x.array.reshape(-1, 3)
            P["damping"][:] = (m.damping / dt) * lay.lumped_area[:n, None] * (u[:n] - up[:n])
        self.damping_power = 0.0
        for tc in self.tools:
            v_tool = (float(tc.tt.s.value) - float(tc.tt.s_prev.value)) / dt
            self.damping_power += tc.add_residual(P["tools"], x, velocity, v_tool)
        if self.ply_contact is not None:
            self.ply_contact.add_residual(P["ply_contact"], u)
        R = self.R
        np.add(P["elastic"], P["body"], out=R)
        for g in ("damping", "tools", "ply_contact"):
            R += P[g]
        return R

    # ------------------------------------------------------------------ energies
    def internal_energy(self) -> float:
        """Stored elastic energy of membrane and bending (N mm, global; collective)."""
        m = self.model
        e = m.comm.allreduce(fem.assemble_scalar(m.membrane_energy_form))
        if self.bending is not None:
            e += self.bending.energy()
        return e
