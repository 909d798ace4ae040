"""The residual R(u) of a ``FormingModel`` evaluated term by term for the explicit driver.

Every term keeps its definition in UFL (``drape_fenicsx.forms``); what changes is how it is
evaluated:

| term | evaluation |
| --- | --- |
| membrane of woven fabrics (closed-form laws) | compiled kernel of dW/dF (``explicit/woven_membrane.py``) |
| membrane of other materials, viscosity, rate terms | their own UFL residual, assembled by DOLFINx (1-point FFCx kernel) |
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
from dolfinx import fem, la

from drape_fenicsx.explicit.assembled import AssembledTerm
from drape_fenicsx.explicit.bending import NumpyBending
from drape_fenicsx.explicit.layout import NodalLayout
from drape_fenicsx.explicit.ply_contact import ExplicitPlyContact
from drape_fenicsx.explicit.tool_contact import ExplicitToolContact
from drape_fenicsx.explicit.woven_membrane import WovenMembraneForces, kernel_applies
from drape_fenicsx.terms import DampingTerm, GravityTerm, InertiaTerm, PseudoTimeTerm, StageHoldTerm


def membrane_residuals(membrane, sections=None):
    """UFL residuals of a ``MembraneTerm``: (elastic energy of the given sections (all: None;
    none left: None), viscous and rate terms or None); their sum is the term's residual."""
    u, v = membrane.u, membrane.v
    keep = range(len(membrane.sections)) if sections is None else sections
    parts = [membrane.energy_densities[k] * membrane.sections[k][1] for k in keep]
    elastic = ufl.derivative(sum(parts[1:], parts[0]), u, v) if parts else None
    rate = None
    if membrane.viscous_potential is not None:
        rate = ufl.derivative(membrane.viscous_potential, u, v)
    if membrane.rate_residual is not None:
        rate = membrane.rate_residual if rate is None else rate + membrane.rate_residual
    return elastic, rate


class ExplicitForces:
    """R(u) of ``model`` as a nodal array (n_owned, 3); see the module docstring.

    The state it reads is the model's: ``ply.u`` (u_n), ``ply.u_prev`` (u_{n-1}), ``model.dt``
    (the last step, for slip rates and velocities), each tool's ``s`` / ``s_prev``. Terms
    without a dedicated kernel (process add-ons, new terms) are assembled from their own UFL
    residual, and their ``start_increment`` / ``update`` hooks are called every step.
    """

    def __init__(self, model, screening_margin_mm=0.25, repair_fraction=0.1):
        self.model = model
        ply = model.ply
        self.layout = lay = NodalLayout(ply.V, model.jit_options)
        self.X = ply.reference_points()
        jit = model.jit_options
        # woven layers with closed-form laws: the compiled kernel; any other layer: its UFL residual
        woven = [k for k, layer in enumerate(ply.layers) if kernel_applies(layer.material)]
        others = [k for k in range(len(ply.layers)) if k not in woven]
        self.woven = WovenMembraneForces(lay, self.X, ply, woven) if woven else None
        elastic, rate = membrane_residuals(model.membrane, others)
        self.membrane = None if elastic is None else AssembledTerm("membrane", elastic, jit)
        # assembled terms that store no elastic energy: viscosity, rate terms, pressure, add-ons
        self.body_terms = [] if rate is None else [AssembledTerm("membrane_rate", rate, jit)]
        self.hooked = []  # terms whose hooks are called every step (loads that follow the time)
        thickness = ply.thickness.x.array if isinstance(ply.thickness, fem.Function) else ply.thickness
        self.tools = [ExplicitToolContact(tt, lay, thickness, margin_mm=screening_margin_mm)
                      for tt in model.tool_terms]
        self.bending = None
        if model.bending is not None:
            b = model.bending
            clamped = None
            if b.clamp_ds is not None:  # edges whose rotation is held (normal kept at +z)
                clamped = np.asarray(ply.facet_tags.find(model.clamp_tag), dtype=np.int64)
            self.bending = NumpyBending(lay, b.law, b.D, self.X, clamped_facets=clamped)
        self.ply_contact = None
        if model.ply_contact is not None:
            self.ply_contact = ExplicitPlyContact(model.ply_contact, lay, self.X, repair_fraction=repair_fraction)
        self.gravity = None
        self.damping = None
        self.hold = None
        dedicated = {id(model.membrane), *(id(t) for t in model.tool_terms)}
        for term in model.terms:
            if id(term) in dedicated or term is model.bending or term is model.ply_contact:
                continue
            if isinstance(term, InertiaTerm):
                continue  # the explicit driver integrates the mass itself
            if isinstance(term, PseudoTimeTerm):
                continue  # only the implicit equilibrium check gives it a stiffness
            if isinstance(term, GravityTerm):  # constant in u: assembled once
                g = fem.assemble_vector(fem.form(term.residual, jit_options=jit))
                g.scatter_reverse(la.InsertMode.add)
                self.gravity = g.array.reshape(-1, 3)[: lay.n_owned].copy()
            elif isinstance(term, DampingTerm):
                self.damping = term.coefficient
            elif isinstance(term, StageHoldTerm):
                self.hold = term
            elif term.residual is not None:
                self.body_terms.append(AssembledTerm(term.name, term.residual, jit))
                self.hooked.append(term)
            else:
                raise NotImplementedError(f"the explicit driver cannot evaluate the term {term.name!r} "
                                          "(no UFL residual and no explicit kernel)")
        self.R = np.zeros((lay.n_owned, 3))
        self._element = np.zeros((lay.n_local, 3))
        # residual of each group of terms at the last evaluation, owned rows
        self.parts = {g: np.zeros((lay.n_owned, 3)) for g in self.GROUPS}
        self.damping_power = 0.0

    # ------------------------------------------------------------------ evaluation
    GROUPS = ("elastic", "body", "damping", "tools", "ply_contact")

    def positions(self) -> np.ndarray:
        return self.X + self.model.ply.u.x.array.reshape(-1, 3)

    def evaluate(self, velocity=None) -> np.ndarray:
        """Residual at the model's state; owned rows complete (ghost contributions added).

        Each group's part is kept in ``self.parts`` (owned rows) for the work bookkeeping:
        elastic (membrane energy, bending), body (gravity, follower pressure, viscous and
        rate terms of the membrane and of the bending, stage hold springs), damping, tools,
        ply_contact.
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
        if self.woven is not None:
            self.woven.add_residual(E, x)
        if self.membrane is not None:
            self.membrane.add_residual(E)
        if self.bending is not None:
            self.bending.update(x)
            self.bending.add_force(E)
        lay.add_ghosts_to_owners(E)
        P["elastic"][:] = E[:n]
        for term in self.hooked:
            term.update()
        if self.body_terms:
            E[:] = 0.0
            for term in self.body_terms:
                term.add_residual(E)
            lay.add_ghosts_to_owners(E)
            P["body"][:] = E[:n]
        if self.bending is not None and self.bending.rate_dependent:
            # bending viscosity: its force is dissipative, booked with the membrane rate terms
            E[:] = 0.0
            self.bending.add_rate_force(E)
            lay.add_ghosts_to_owners(E)
            P["elastic"] -= E[:n]
            P["body"] += E[:n]
        if self.gravity is not None:
            P["body"] += self.gravity[:n]
        if self.hold is not None:
            a = self.hold.activity.x.array[:n]
            P["body"] += self.hold.stiffness * ((1.0 - a) * lay.lumped_area[:n])[:, None] * u[:n]
        dt = float(m.dt.value)
        if self.damping is not None:
            up = m.ply.u_prev.x.array.reshape(-1, 3)
            P["damping"][:] = (self.damping / dt) * lay.lumped_area[:n, None] * (u[:n] - up[:n])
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
    def start_step(self, t_new: float, dt: float):
        """Loads of the terms assembled from UFL (pressures, add-ons) at the time t_new; a
        rate-dependent bending law (bending viscosity) gets the curvature of the last step."""
        for term in self.hooked:
            term.start_increment(t_new, dt)
        b = self.bending
        if b is not None and not getattr(b.law, "is_linear", True) and dt > 0:
            b.kappa_prev, b.dt = b.kappa.copy(), dt

    def internal_energy(self) -> float:
        """Stored elastic energy of membrane and bending (N mm, global; collective)."""
        m = self.model
        e = m.comm.allreduce(fem.assemble_scalar(m.membrane.energy_form))
        if self.bending is not None:
            self.bending.update(self.positions())  # (the moments of the next step are the same)
            e += self.bending.energy()
        return e
