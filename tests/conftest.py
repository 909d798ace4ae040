"""Shared fixtures and helpers. Tests run serially unless marked ``mpi``."""

import json
import os
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("PYVISTA_OFF_SCREEN", "true")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import drape_fenicsx  # noqa: E402,F401  (backend selection before dolfinx)

SHARED = Path(__file__).resolve().parents[2] / "shared"
REPO = Path(__file__).resolve().parents[1]


def demo_case(changes=None, name: str = "hemisphere"):
    """The case of ``demos/<name>.toml`` with typed overrides (dotted keys, validated like the file)."""
    from drape_fenicsx.case import load_case

    case = load_case(REPO / "demos" / f"{name}.toml")
    return case.updated(changes) if changes else case


def solve_steps(model, solver, times):
    """Advance ``model`` through the given end times; fail the test if Newton fails."""
    t_prev = model.time
    for t in times:
        model.set_increment(t, t - t_prev)
        ok, its, reason = solver.solve()
        assert ok, f"Newton failed at t={t} (reason {reason}, {its} iterations)"
        model.accept()
        t_prev = t


def read_strict_json(path):
    """A results file parsed as strict JSON: NaN, Infinity and -Infinity are refused."""
    def refuse(token):
        raise ValueError(f"{path} holds {token}, which is not JSON")
    return json.loads(Path(path).read_text(), parse_constant=refuse)


def everywhere(x):
    return np.full(x.shape[1], True)


@pytest.fixture
def shared_dir():
    if not SHARED.is_dir():
        pytest.skip("../shared is not available")
    return SHARED
