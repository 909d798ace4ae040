"""Shear along lines of the flat blank (``postprocess.lines``): a ply sheared on one half only
(u_y = k max(x - x_m, 0): fibres 0/90 turn by atan k on that half) gives atan k deg on that half
of a line across it, 0 on the other, NaN beyond the blank; 1 and 2 ranks sample the same values."""

import math

import numpy as np
import pytest
from mpi4py import MPI

import drape_fenicsx  # noqa: F401
from drape_fenicsx.materials import FibreTension, ShearLaw, WovenFabric
from drape_fenicsx.meshes.blank import structured_rectangle
from drape_fenicsx.model import FormingModel
from drape_fenicsx.ply import Ply
from drape_fenicsx.postprocess.lines import rms_difference, shear_along_lines

K = 0.4


def _profiles(comm):
    msh, _ = structured_rectangle(comm, 40.0, 10.0, 48, 4)
    ply = Ply(msh, WovenFabric((FibreTension(1000.0), FibreTension(1000.0)), ShearLaw((0.05,))), 0.5, (0.0, 90.0))
    model = FormingModel(ply, [], damping=0.0, bending=False)
    X = ply.reference_points()
    lo = comm.allreduce(X[:, 0].min(), MPI.MIN)
    hi = comm.allreduce(X[:, 0].max(), MPI.MAX)
    ylo = comm.allreduce(X[:, 1].min(), MPI.MIN)
    yhi = comm.allreduce(X[:, 1].max(), MPI.MAX)
    xm, ym = 0.5 * (lo + hi), 0.5 * (ylo + yhi)
    ply.u.interpolate(lambda x: np.vstack([0 * x[0], K * np.maximum(x[0] - xm, 0.0), 0 * x[0]]))
    ply.u.x.scatter_forward()
    lines = {"along x": ((lo - 5.0, ym + 0.3), (hi + 5.0, ym + 0.3))}
    return shear_along_lines(model, lines, spacing_mm=0.5), xm, lo, hi


def _check(prof, xm, lo, hi):
    p = prof["along x"]
    x = lo - 5.0 + p["s_mm"]
    v = p[next(k for k in p if k != "s_mm")]
    outside = (x < lo - 1e-9) | (x > hi + 1e-9)
    assert np.isnan(v[outside]).all() and np.isfinite(v[~outside]).all()
    sheared, flat = x > xm + 1.0, (x < xm - 1.0) & ~outside
    sheared &= ~outside
    np.testing.assert_allclose(v[sheared], math.degrees(math.atan(K)), atol=1e-9)
    np.testing.assert_allclose(v[flat], 0.0, atol=1e-9)
    shifted = {"along x": {"s_mm": p["s_mm"], "ply": v + 1.5}}
    assert rms_difference(prof, {"along x": {"s_mm": p["s_mm"], **{k: w for k, w in p.items() if k != "s_mm"}}}) == 0.0
    assert rms_difference({"along x": {"s_mm": p["s_mm"], "ply": v}}, shifted) == pytest.approx(1.5)


def test_shear_along_a_line_of_a_half_sheared_ply():
    prof, xm, lo, hi = _profiles(MPI.COMM_SELF)
    _check(prof, xm, lo, hi)


@pytest.mark.mpi
def test_shear_along_lines_on_two_ranks_equals_one_rank():
    comm = MPI.COMM_WORLD
    prof, xm, lo, hi = _profiles(comm)
    serial, *_ = _profiles(MPI.COMM_SELF)
    if comm.rank == 0:
        _check(prof, xm, lo, hi)
        for k, v in prof["along x"].items():
            np.testing.assert_allclose(v, serial["along x"][k], atol=1e-12)
    else:
        assert prof is None
