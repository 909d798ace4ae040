"""Body and surface loads, inertia, and the numerical damping of a free-floating blank."""

import ufl


def gravity_potential(u, areal_mass, gravity):
    """Potential of the ply weight: -m_A g . u  (m_A in t/mm^2, g in mm/s^2 -> N/mm)."""
    return -areal_mass * ufl.dot(gravity, u)


def damping_potential(u, u_prev, coefficient, dt):
    """Nodal (mass-proportional style) damping c/(2 dt) |u - u_n|^2, c in N s/mm^3.

    A blank that floats free before friction engages has no in-plane stiffness (singular
    Jacobian). This term is a viscous drag on the absolute velocity in physical time; its
    force c * v * area is reported in the run summary so one can check it is negligible.
    """
    du = u - u_prev
    return coefficient / (2.0 * dt) * ufl.dot(du, du)


def inertia_potential(u, u_prev, v_prev, areal_mass, dt):
    """Backward-Euler incremental potential of the ply's inertia, m_A/(2 dt^2) |u - u_n - dt v_n|^2.

    m_A in t/mm^2 (N s^2/mm^3), v_n the velocity of the last step (mm/s). Its derivative is
    m_A (v - v_n)/dt, the inertial force per area with v = (u - u_n)/dt. In a quasi-static
    forming run it is a regularisation (usually with the mass scaled up, as explicit forming
    codes do): where the equilibrium path has a limit point (a wrinkle snapping through) the
    step still has a solution, and at the normal step sizes the term is negligible.
    """
    a = velocity_change_increment(u, u_prev, v_prev, dt)
    return areal_mass / (2.0 * dt**2) * ufl.dot(a, a)


def velocity_change_increment(u, u_prev, v_prev, dt):
    """u - u_n - dt v_n = dt (v - v_n): divided by dt^2 it is the backward-Euler acceleration."""
    return u - u_prev - dt * v_prev


def follower_pressure_residual(kin, pressure, v):
    """Residual of a pressure p acting on the face the normal points to: force -p n dA.

    n dA = (g1 x g2) dX, so R = + p (g1 x g2) . v per unit reference area.
    """
    return pressure * ufl.dot(ufl.cross(kin.g1, kin.g2), v)
