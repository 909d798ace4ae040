"""Membrane energies of a ply (per unit reference area, N/mm)."""

import ufl


def membrane_energy(kin, material):
    """Hyperelastic membrane energy density of ``material`` for kinematics ``kin``."""
    return material.energy_density(kin)


def viscous_rate_potential(kin, E_prev, eta, dt):
    """Newtonian membrane viscosity in rate form: eta/(2 dt) |E - E_n|^2.

    Its variation gives the viscous stress eta dE/dt with dE/dt = (E - E_n)/dt, i.e. the
    AniForm-style "slight viscosity" of the fibre-placement paper section 4, in physical time.
    """
    dE = kin.E - E_prev
    return eta / (2.0 * dt) * ufl.inner(dE, dE)
