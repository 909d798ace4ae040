"""Body terms of the blank: gravity, numerical damping, inertia, the hold springs of plies that
have not joined a sequential-forming run yet, and a follower pressure.

Per unit reference area, with the quadrature of ``forms/quadrature.py`` (gravity and pressure
degree 1, damping, inertia and hold springs the vertex rule):

    gravity    Pi = -m_A g . u                                 (m_A t/mm^2, g mm/s^2)
    damping    Pi = c/(2 dt) |u - u_n|^2                        (c N s/mm^3)
    inertia    Pi = s m_A/(2 dt^2) |u - u_n - dt v_n|^2         (s: mass scaling)
    hold       Pi = k/2 (1 - a) |u|^2                           (a: 1 on active plies, 0 on held ones)
    pseudo     Pi = k/2 |u - u_a|^2                             (k N/mm^3, u_a the last pseudo-time state)
    pressure   R  = p(t) (g1 x g2) . v                          (force -p n dA, p MPa)
"""

from __future__ import annotations

import numpy as np
import ufl
from dolfinx import fem

from drape_fenicsx.forms import body
from drape_fenicsx.forms.quadrature import dx_linear, dx_vertex
from drape_fenicsx.terms.base import State, Term, assemble_sum


class GravityTerm(Term):
    """Weight of the blank. ``gravity``: the acceleration (Constant, mm/s^2, may be changed)."""

    name = "gravity"

    def __init__(self, blank, gravity_mm_s2, v):
        self.areal_mass = blank.areal_mass
        self.gravity = fem.Constant(blank.mesh, np.asarray(gravity_mm_s2, dtype=float))
        self.potential = body.gravity_potential(blank.u, blank.areal_mass, self.gravity) * dx_linear(blank.mesh)
        self.residual = ufl.derivative(self.potential, blank.u, v)

    def state(self) -> State:
        return State(scalars={"gravity": [float(g) for g in self.gravity.value]})

    def restore(self, state: State):
        self.gravity.value[:] = state.scalars["gravity"]


class DampingTerm(Term):
    """Viscous drag c v on the absolute velocity (``coefficient`` c in N s/mm^3)."""

    name = "damping"

    def __init__(self, blank, coefficient: float, dt, v, jit_options=None):
        self.coefficient = float(coefficient)
        dxv = dx_vertex(blank.mesh)
        self.potential = body.damping_potential(blank.u, blank.u_prev, self.coefficient, dt) * dxv
        self.residual = ufl.derivative(self.potential, blank.u, v)
        vel = (blank.u - blank.u_prev) / dt
        self.force_forms = [fem.form(self.coefficient * vel[i] * dxv, jit_options=jit_options) for i in range(3)]
        self._comm = blank.mesh.comm

    def force(self) -> np.ndarray:
        """Net damping force of the last step (N)."""
        return np.array([assemble_sum(f, self._comm) for f in self.force_forms])


class InertiaTerm(Term):
    """Backward-Euler inertia of the scaled areal mass, ``inertial_mass`` = scaling x m_A.

    ``v_prev`` (velocity of the last accepted step) is refreshed from ``velocity()`` at the
    start of every increment (zero before the first one).
    """

    name = "inertia"

    def __init__(self, blank, mass_scaling: float, dt, v, velocity, jit_options=None):
        self.mass_scaling = float(mass_scaling)
        self.inertial_mass = self.mass_scaling * blank.areal_mass
        self.v_prev = fem.Function(blank.V, name="velocity_previous")
        self._velocity = velocity
        dxv = dx_vertex(blank.mesh)
        self.potential = body.inertia_potential(blank.u, blank.u_prev, self.v_prev, self.inertial_mass, dt) * dxv
        self.residual = ufl.derivative(self.potential, blank.u, v)
        acc = body.velocity_change_increment(blank.u, blank.u_prev, self.v_prev, dt) / dt**2
        self.force_forms = [fem.form(self.inertial_mass * acc[i] * dxv, jit_options=jit_options) for i in range(3)]
        self._comm = blank.mesh.comm

    def start_increment(self, t_new, dt):
        vel = self._velocity()
        self.v_prev.x.array[:] = 0.0 if vel is None else vel

    def force(self) -> np.ndarray:
        """Net inertial force of the (scaled) mass over the last step (N)."""
        return np.array([assemble_sum(f, self._comm) for f in self.force_forms])


class StageHoldTerm(Term):
    """Stiff springs ``stiffness`` (N/mm^3) holding the plies of later stages flat (activity 0)."""

    name = "stage_hold"

    def __init__(self, blank, stiffness: float, v):
        self.stiffness = float(stiffness)
        self.activity = blank.activity
        u = blank.u
        self.potential = 0.5 * self.stiffness * (1.0 - self.activity) * ufl.dot(u, u) * dx_vertex(blank.mesh)
        self.residual = ufl.derivative(self.potential, u, v)


class PseudoTimeTerm(Term):
    """Springs ``stiffness`` (a Constant, N/mm^3; zero unless set) to an anchor state ``anchor``.

    The pseudo-time term of a continuation towards equilibrium (``explicit/equilibrium.py``):
    each pseudo step solves R(u) + k (u - u_a) = 0 with u_a the state of the step before, the
    proximal regularisation of backward Euler in pseudo time with a mass k dtau^2. It leaves
    the friction history (``u_prev``) alone, and with k = 0 the model is the quasi-static one.
    The explicit driver does not evaluate it.
    """

    name = "pseudo_time"

    def __init__(self, blank, v):
        self.stiffness = fem.Constant(blank.mesh, 0.0)
        self.anchor = fem.Function(blank.V, name="pseudo_time_anchor")
        d = blank.u - self.anchor
        self.potential = 0.5 * self.stiffness * ufl.dot(d, d) * dx_vertex(blank.mesh)
        self.residual = ufl.derivative(self.potential, blank.u, v)


class FollowerPressureTerm(Term):
    """Pressure p(t) (MPa, callable ``pressure_fn``) following the normal of the blank, over
    ``measure`` (default the whole blank); ``pressure`` is the Constant."""

    name = "pressure"

    def __init__(self, blank, pressure_fn, v, measure=None, name=None):
        self.pressure_fn = pressure_fn
        self.name = name or self.name
        self.pressure = fem.Constant(blank.mesh, 0.0)
        self.measure = dx_linear(blank.mesh) if measure is None else measure
        self.residual = body.follower_pressure_residual(blank.kin, self.pressure, v) * self.measure

    def start_increment(self, t_new, dt):
        self.pressure.value = float(self.pressure_fn(t_new))

    def state(self) -> State:
        return State(scalars={"pressure": float(self.pressure.value)})

    def restore(self, state: State):
        self.pressure.value = state.scalars["pressure"]
