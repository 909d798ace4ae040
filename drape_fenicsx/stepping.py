"""Adaptive load stepping in physical time.

The increment grows by ``grow`` after a step that converged in at most ``easy_iterations``
Newton iterations, or after ``recover_after`` steps in a row that each converged within
``hard_iterations`` (so a step cut back at a transient difficulty recovers even where every
step needs 7-10 iterations, as on multi-ply stacks with contact: without it the double dome
on 5 mm elements went on at 1/8 of its step for the rest of the stroke); it shrinks by
``shrink`` after a step that needed more than ``hard_iterations``, and is cut back by
``cutback`` and retried when Newton fails. Below
``dt_min`` the run stops with a ``ConvergenceError`` (results up to the last converged
increment are kept by the caller).
"""

from __future__ import annotations

from dataclasses import dataclass

from drape_fenicsx.errors import ConvergenceError


@dataclass
class IncrementControl:
    t_end: float
    dt_initial: float
    dt_min: float
    dt_max: float
    grow: float = 1.5
    shrink: float = 0.7
    cutback: float = 0.5
    easy_iterations: int = 5
    hard_iterations: int = 12
    max_cutbacks: int = 12
    recover_after: int = 3

    def __post_init__(self):
        self.dt = min(self.dt_initial, self.dt_max)
        self.cutbacks = 0
        self.total_cutbacks = 0
        self.steady = 0  # steps in a row converged within hard_iterations at this dt

    def next_dt(self, t: float) -> float:
        remaining = self.t_end - t
        dt = min(self.dt, remaining)
        # avoid a sliver of a last step
        if remaining - dt < 0.2 * dt:
            dt = remaining
        return dt

    def converged(self, iterations: int):
        self.cutbacks = 0
        self.steady = self.steady + 1 if iterations <= self.hard_iterations else 0
        if iterations <= self.easy_iterations or self.steady >= self.recover_after:
            self.dt = min(self.dt * self.grow, self.dt_max)
            self.steady = 0
        elif iterations > self.hard_iterations:
            self.dt = max(self.dt * self.shrink, self.dt_min)

    def failed(self, t: float, dt: float):
        self.cutbacks += 1
        self.total_cutbacks += 1
        self.steady = 0
        self.dt = dt * self.cutback
        if self.dt < self.dt_min or self.cutbacks > self.max_cutbacks:
            raise ConvergenceError(
                f"Newton did not converge at t = {t:.6g} s even with the increment cut back to "
                f"{dt:.3g} s (minimum {self.dt_min:.3g} s). Results up to t = {t:.6g} s are kept. "
                "Try a smaller [solver] min_increment, more damping, a softer contact penalty, "
                "or check the tool set-up.")

    def state(self):
        """Step size and cut-back counters (for checkpoints)."""
        from drape_fenicsx.terms import State

        return State(scalars={"dt": self.dt, "cutbacks": self.cutbacks, "total_cutbacks": self.total_cutbacks,
                              "steady": self.steady})

    def restore(self, state):
        sc = state.scalars
        self.dt, self.cutbacks, self.total_cutbacks, self.steady = sc["dt"], sc["cutbacks"], sc["total_cutbacks"], \
            sc["steady"]

    def done(self, t: float) -> bool:
        return t >= self.t_end * (1 - 1e-12)
