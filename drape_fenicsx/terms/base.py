"""The term protocol: one contribution to the forming residual and the state it owns.

A ``FormingModel`` is a list of terms (``model.terms``): membrane, body loads, one contact
term per tool, bending, ply-ply contact, process add-ons. Each term

* has a ``name`` (unique in its model) and a ``residual``: its UFL contribution, a 1-form in
  the model's test function (or None when it is assembled outside UFL, as ply-ply contact).
  The model's residual is the sum of the terms' residuals, and every one of them compiles and
  assembles alone with ``fem.form(term.residual)``;
* follows the increment through four hooks, called by the model in the order of its list:
  ``start_increment(t_new, dt)`` (loads and prescribed motions at the new time, history at the
  start of the increment), ``update()`` (before every residual evaluation: moments, projections,
  closest points, force control), ``accept()`` (the increment converged), ``reject()`` (it will
  be retried smaller). ``update`` may set ``domain_error`` to a message when the state is
  outside the term's domain (the solver then shortens the Newton step or cuts back);
* gives its state for a checkpoint: ``state()`` returns a ``State`` (nodal arrays with their
  function space, JSON-able scalars) and ``restore(state)`` puts it back. Nodal arrays cover
  the local nodes (owned, then ghosts), shape (n_local, block size).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class State:
    """What a term (or the model, solver, ...) needs to continue exactly from a checkpoint.

    nodal: name -> (function space, array (n_local, bs) or None when not set yet);
    scalars: JSON-able values.
    """

    nodal: dict = field(default_factory=dict)
    scalars: dict = field(default_factory=dict)

    def add(self, name: str, function):
        """Record a ``fem.Function`` (its values are copied at write time, not now)."""
        bs = function.function_space.dofmap.index_map_bs
        self.nodal[name] = (function.function_space, function.x.array.reshape(-1, bs))
        return self

    def put(self, name: str, function):
        """Copy the restored array ``name`` into ``function`` (no-op when absent)."""
        a = self.nodal.get(name, (None, None))[1]
        if a is not None:
            function.x.array[:] = np.asarray(a).ravel()


class Term:
    """Base of the residual terms (see the module docstring); every hook defaults to nothing."""

    name = "term"
    residual = None
    domain_error = None

    def start_increment(self, t_new: float, dt: float):
        pass

    def update(self):
        pass

    def accept(self):
        pass

    def reject(self):
        pass

    def state(self) -> State:
        return State()

    def restore(self, state: State):
        pass


def assemble_sum(form, comm) -> float:
    """A compiled scalar form assembled and summed over the ranks."""
    from dolfinx import fem
    from mpi4py import MPI

    return comm.allreduce(fem.assemble_scalar(form), op=MPI.SUM)
