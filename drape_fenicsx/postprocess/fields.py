"""Per-ply defect fields: shear, fibre directions, transverse strain flags, thickness, slip, contact.

All fields are evaluated at the model's current displacement (call after ``model.accept()``).
Cell fields are DG0 (one value per triangle: P1 strains are constant per cell), nodal ones
P1. The returned Functions belong to the post-processor (one set per model, refilled by every
call); copy ``f.x.array`` if an earlier state must be kept.

Kinematics (``drape_fenicsx.kinematics``; F the 3x2 tangent map, C = F^T F, E = (C - I)/2):

* shear angle gamma = theta0 - acos(f1.f2 / (|f1||f2|)), f_i = F a_i (deg; positive when
  the fibres close up; theta0 the reference angle between the families);
* deformed fibre directions d_i = F a_i / |F a_i| (unit 3-vectors, global axes);
* transverse Green-Lagrange strain of family i: E_t,i = b_i . E b_i with b_i the reference
  in-plane unit vector perpendicular to a_i (``PlyKinematics.transverse_green_lagrange``).
  "Investigation and simulation of forming behaviour of preforms made by direct fibre
  placement" (AniForm, sec. 5.2) reads E_t > +25 % as gaps between tows and E_t < -10 % as compressed
  (wrinkled) tows; both thresholds are parameters. Flags: +1 gap, -1 compression, 0 sound;
  the combined flag is +1 if either family gaps, else -1 if either is compressed. A UD ply
  has one family: its second direction is the material line perpendicular to the fibre
  (shear = change of the angle between the two, as ``UDPrepreg.shear_angle``), whose
  "transverse" strain is the fibre strain; it is reported but never flagged.
  For a woven ply the transverse direction of one family is (nearly) the other family, so
  its E_t mostly shows that family's stretch; the indicator is meant for UD / NCF plies.

Thickness and fibre volume fraction from the area change J = |g1 x g2| = A/A0 (the fibre
volume per reference area, Vf0 t0, is conserved - fibres neither stretch much nor leave):

    Vf t J = Vf0 t0.

One more assumption closes it (``law``):

* ``"compaction"`` (default, the assumption behind the area-locking function of "Prediction quality of
  macroscopic forming simulation of non-crimp fabrics for aerospace applications", sec. 3): the
  ply keeps its nominal (cavity) thickness t0 while the in-plane compaction packs the fibres,
  Vf = Vf0 / J, until the maximum packing Vf_max = 0.907 (hexagonal packing pi/(2 sqrt 3),
  as in that paper) is reached; beyond it the ply thickens, t = t0 Vf0 / (J Vf_max). Where the area
  grows (J > 1, gaps), Vf = Vf0 / J < Vf0 at t = t0 (a smeared estimate over tows and gaps).
* ``"volume"``: the ply volume is conserved (incompressible ply, the analogue of a shell
  section Poisson ratio 0.5): t = t0 / J, Vf = Vf0. Vf_max is not used.

Vf0 defaults to 0.6 (the non-crimp fabric paper's value for the targeted cavity height) and is a parameter.
A pressure-dependent compaction law (e.g. Toll's p = k (Vf^n - Vf0^n)) is not implemented:
the through-thickness pressure of inner plies is only known at the slave nodes of ply-ply
contact.

Inter-ply slip and contact state (stacks with ``model.ply_contact``; every node of ply k > 0
is a slave of the nearest ply below, see ``drape_fenicsx.ply_contact``):

* accumulated slip: ``PlyContact.slip_accumulated``, the path length (mm) of the sliding of
  the two faces in contact, summed over the accepted increments: the slave's lower face
  against the master's upper face at the point under it (``PlyContact.interface_slip_increment``;
  the turn of the offset between the mid-surfaces where the stack bends is not slip);
* net slip: the distance, now, between the point of the lower ply under the slave node and
  the lower ply's material point that lay under it in the flat reference stack (mm):
  x_m0(t) = sum_j xi_j x_j(t) on the master triangle found once in the reference, x_m(t)
  the slave's projection on the master triangle it is paired with now (on the plane of the
  initial triangle if it is not paired), net = |d - (d.n) n|, d = x_m - x_m0, n the normal
  there. Both figures follow the same point over the lower ply, so the path is never shorter
  than the distance (up to the lower ply's own stretch between the two points after the
  slip, which the net distance includes); slave nodes with no master below them at the
  start (beyond a smaller lower ply) have no net slip (``slip_defined`` = 0);
* contact state per slave node, in the convention of Fig. 5 of "Experimental and numerical
  investigation of the contact behavior during FE forming simulation ... in wet compression
  molding": -1 pressure (p > tol), +1 tension
  (p < -tol, adhesive laws such as ``Tack`` or ``CrossCoulombAdhesion``), 0 no contact. The
  pressure is the one ``PlyContact.record()`` stored at the last ``model.accept()``; nodes of
  the bottom ply (masters only) are 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import ufl
from dolfinx import fem
from scipy.spatial import cKDTree

from drape_fenicsx.postprocess.layers import (cache, dg0_space, function, layers_of, set_cell_values,
                                              set_node_values)

VF_MAX = 0.907  # area-locking limit of the non-crimp fabric paper: hexagonal packing, pi / (2 sqrt 3)
THICKNESS_LAWS = ("compaction", "volume")


# ============================================================================ cell kinematics
@dataclass
class CellState:
    """Cell-wise kinematics at the current state, over all local cells (owned first).

    shear_deg (Nc,), fibre (2, Nc, 3) unit deformed directions, transverse_strain (2, Nc),
    area_ratio J (Nc,), normal (Nc, 3), area_ref / area (Nc,) reference / deformed areas (mm^2).
    """

    shear_deg: np.ndarray
    fibre: np.ndarray
    transverse_strain: np.ndarray
    area_ratio: np.ndarray
    normal: np.ndarray
    area_ref: np.ndarray

    @property
    def area(self) -> np.ndarray:
        return self.area_ratio * self.area_ref


def _cell_expression(model):
    c = cache(model)
    if "cell_expr" not in c:
        kin = layers_of(model).kin
        d1, d2 = kin.fibre_direction
        n = kin.normal
        vec = ufl.as_vector([kin.shear_angle * 180.0 / math.pi, d1[0], d1[1], d1[2], d2[0], d2[1], d2[2],
                             kin.transverse_green_lagrange(0), kin.transverse_green_lagrange(1), kin.area_ratio,
                             n[0], n[1], n[2]])
        space = dg0_space(model, (13,))
        c["cell_expr"] = (fem.Expression(vec, space.element.interpolation_points,
                                         jit_options=getattr(model, "jit_options", None)),
                          fem.Function(space))
    return c["cell_expr"]


def cell_state(model) -> CellState:
    """Evaluate the cell kinematics once (one compiled Expression for all cell fields)."""
    lv = layers_of(model)
    expr, f = _cell_expression(model)
    model.ply.u.x.scatter_forward()
    f.interpolate(expr)
    dofs = f.function_space.dofmap.list[:, 0]
    a = f.x.array.reshape(-1, 13)[dofs][: lv.n_cells_local]
    return CellState(shear_deg=a[:, 0].copy(), fibre=np.stack([a[:, 1:4], a[:, 4:7]]),
                     transverse_strain=np.stack([a[:, 7], a[:, 8]]), area_ratio=a[:, 9].copy(),
                     normal=a[:, 10:13].copy(), area_ref=lv.area_ref)


# ============================================================================ cell fields
def shear_angle(model, state: CellState | None = None) -> fem.Function:
    """Shear angle (deg, DG0) of every ply."""
    state = state or cell_state(model)
    f = function(model, "shear_angle_deg")
    set_cell_values(f, state.shear_deg)
    return f


def fibre_directions(model, state: CellState | None = None) -> tuple[fem.Function, fem.Function]:
    """Deformed unit fibre directions of both families (DG0, 3 components, global axes)."""
    state = state or cell_state(model)
    out = []
    for i in range(2):
        f = function(model, f"fibre{i + 1}_direction", shape=(3,))
        set_cell_values(f, state.fibre[i])
        out.append(f)
    return tuple(out)


@dataclass
class TransverseStrain:
    """E_t per family, flags per family (+1 gap / -1 compression / 0) and the combined flag."""

    strain: tuple
    flag: tuple
    combined: fem.Function
    gap_threshold: float
    compression_threshold: float


def flags_from_strain(et: np.ndarray, gap_threshold: float, compression_threshold: float,
                      two_families: np.ndarray | None = None) -> np.ndarray:
    """Flags (2, Nc) from E_t (2, Nc); family 2 of UD cells (``two_families`` False) is 0: for a
    UD ply the "second family" is the transverse material line, whose normal is the fibre."""
    fl = np.where(et > gap_threshold, 1.0, np.where(et < compression_threshold, -1.0, 0.0))
    if two_families is not None:
        fl[1] = np.where(two_families, fl[1], 0.0)
    return fl


def combined_flag(flags: np.ndarray) -> np.ndarray:
    """+1 if any family gaps, else -1 if any family is compressed, else 0 (flags (2, Nc))."""
    return np.where((flags > 0).any(axis=0), 1.0, np.where((flags < 0).any(axis=0), -1.0, 0.0))


def transverse_strain(model, gap_threshold: float = 0.25, compression_threshold: float = -0.10,
                      state: CellState | None = None) -> TransverseStrain:
    """Transverse Green-Lagrange strain b.E.b of both families with gap / compression flags."""
    if not compression_threshold < 0 < gap_threshold:
        raise ValueError("need compression_threshold < 0 < gap_threshold")
    state = state or cell_state(model)
    strains, flags = [], []
    fl = flags_from_strain(state.transverse_strain, gap_threshold, compression_threshold,
                           layers_of(model).cell_two_families)
    for i in range(2):
        s = function(model, f"transverse_strain{i + 1}")
        set_cell_values(s, state.transverse_strain[i])
        f = function(model, f"transverse_flag{i + 1}")
        set_cell_values(f, fl[i])
        strains.append(s)
        flags.append(f)
    comb = function(model, "transverse_flag")
    set_cell_values(comb, combined_flag(fl))
    return TransverseStrain(tuple(strains), tuple(flags), comb, gap_threshold, compression_threshold)


def thickness_vf_values(J: np.ndarray, t0: np.ndarray, vf0: float, vf_max: float = VF_MAX,
                        law: str = "compaction") -> tuple[np.ndarray, np.ndarray]:
    """(t, Vf) from the area ratio J and the nominal thickness t0 (see the module docstring)."""
    if law not in THICKNESS_LAWS:
        raise ValueError(f"unknown thickness law {law!r}; use one of {THICKNESS_LAWS}")
    if not 0.0 < vf0 <= vf_max <= 1.0:
        raise ValueError("need 0 < vf0 <= vf_max <= 1")
    J = np.asarray(J, dtype=float)
    t0 = np.broadcast_to(np.asarray(t0, dtype=float), J.shape)
    if law == "volume":
        return t0 / J, np.full_like(J, vf0)
    vf = np.minimum(vf0 / J, vf_max)
    return t0 * vf0 / (J * vf), vf


def thickness_and_vf(model, vf0: float = 0.6, vf_max: float = VF_MAX, law: str = "compaction",
                     state: CellState | None = None) -> tuple[fem.Function, fem.Function]:
    """Thickness estimate (mm) and fibre volume fraction (DG0) from the area change."""
    lv = layers_of(model)
    state = state or cell_state(model)
    t, vf = thickness_vf_values(state.area_ratio, lv.thickness0[lv.cell_layer], vf0, vf_max, law)
    ft, fv = function(model, "thickness_mm"), function(model, "fibre_volume_fraction")
    set_cell_values(ft, t)
    set_cell_values(fv, vf)
    return ft, fv


# ============================================================================ slip and contact
@dataclass
class SlipFields:
    accumulated: fem.Function  # mm, path length of the tangential slip
    net: fem.Function  # mm, current tangential distance to the initially underlying master point
    defined: fem.Function  # 1 where the node has an initial master point, else 0


def _allgather_positions(lv, values: np.ndarray, N: int) -> np.ndarray:
    n = lv.n_nodes
    parts = lv.comm.allgather((lv.global_nodes[:n], values[:n]))
    out = np.empty((N,) + values.shape[1:])
    for g, v in parts:
        out[g] = v
    return out


def _initial_masters(model):
    """For every owned slave: master triangle (global node ids) and barycentric coordinates
    of the point under it in the flat reference stack (nearest lower ply first)."""
    c = cache(model)
    if "initial_masters" in c:
        return c["initial_masters"]
    pc = model.ply_contact
    lv = layers_of(model)
    X = pc.X_ref  # global reference positions, every rank
    sl = pc.slaves
    Xs = X[pc.global_nodes[sl]][:, :2]
    s_layer = lv.node_layer[sl]
    tri_out = np.full((sl.size, 3), -1, dtype=np.int64)
    xi_out = np.zeros((sl.size, 3))
    P = X[pc.tri][:, :, :2]
    cen = P.mean(axis=1)
    for k in np.unique(s_layer):
        sel = np.flatnonzero(s_layer == k)
        for j in range(int(k) - 1, -1, -1):
            todo = sel[tri_out[sel, 0] < 0]
            tids = np.flatnonzero(pc.tri_layer == j)
            if todo.size == 0:
                break
            if tids.size == 0:
                continue
            nn = min(8, tids.size)
            _, idx = cKDTree(cen[tids]).query(Xs[todo], k=nn)
            idx = np.asarray(idx).reshape(todo.size, nn)
            cand = tids[idx]
            xi = _barycentric_2d(Xs[todo][:, None, :], P[cand])  # (m, nn, 3)
            inside = (xi >= -1e-9).all(axis=2)
            first = np.argmax(inside, axis=1)
            ok = inside[np.arange(todo.size), first]
            rows = todo[ok]
            tri_out[rows] = pc.tri[cand[np.arange(todo.size), first][ok]]
            xi_out[rows] = xi[np.arange(todo.size), first][ok]
    c["initial_masters"] = (tri_out, xi_out)
    return c["initial_masters"]


def _barycentric_2d(p, T):
    """Barycentric coordinates of points p (m, 1, 2) in triangles T (m, nn, 3, 2)."""
    a, b, cc = T[..., 0, :], T[..., 1, :], T[..., 2, :]
    v0, v1, v2 = b - a, cc - a, p - a
    d00, d01, d11 = (v0 * v0).sum(-1), (v0 * v1).sum(-1), (v1 * v1).sum(-1)
    d20, d21 = (v2 * v0).sum(-1), (v2 * v1).sum(-1)
    den = d00 * d11 - d01 * d01
    l1 = (d11 * d20 - d01 * d21) / den
    l2 = (d00 * d21 - d01 * d20) / den
    return np.stack([1.0 - l1 - l2, l1, l2], axis=-1)


def net_slip_values(model) -> tuple[np.ndarray, np.ndarray]:
    """(net slip (owned nodes), defined mask (owned nodes)) at the current displacement."""
    from drape_fenicsx.ply_contact import _project

    lv = layers_of(model)
    net = np.zeros(lv.n_nodes)
    defined = np.zeros(lv.n_nodes, dtype=bool)
    pc = getattr(model, "ply_contact", None)
    if pc is None:
        return net, defined
    tri, xi = _initial_masters(model)
    U = _allgather_positions(lv, model.ply.u.x.array.reshape(-1, 3), pc.N)
    Xc = pc.X_ref + U
    ok = tri[:, 0] >= 0
    sl = pc.slaves[ok]
    P0 = Xc[tri[ok]]  # (n, 3, 3): the initial master triangle, now
    xm0 = np.einsum("ni,nij->nj", xi[ok], P0)
    xs = Xc[pc.global_nodes[sl]]
    nrm = np.cross(P0[:, 1] - P0[:, 0], P0[:, 2] - P0[:, 0])
    nrm /= np.linalg.norm(nrm, axis=1)[:, None]
    xm = xs - ((xs - xm0) * nrm).sum(1)[:, None] * nrm  # not paired: on the initial triangle's plane
    if pc.pairs is not None:
        paired = pc.pairs[ok] >= 0
        P = Xc[pc.tri[pc.pairs[ok][paired]]]
        _, nrm[paired], xm[paired], _ = _project(xs[paired], P, P)
    d = xm - xm0
    dt = d - (d * nrm).sum(1)[:, None] * nrm
    net[sl] = np.linalg.norm(dt, axis=1)
    defined[sl] = True
    return net, defined


def interply_slip(model) -> SlipFields:
    """Accumulated and net inter-ply slip on the slave nodes (P1, mm); zero without a stack."""
    lv = layers_of(model)
    acc = np.zeros(lv.n_nodes)
    pc = getattr(model, "ply_contact", None)
    if pc is not None:
        acc[:] = pc.slip_accumulated[: lv.n_nodes]
    net, defined = net_slip_values(model)
    fa, fn, fd = (function(model, n, "P1") for n in ("slip_accumulated_mm", "slip_net_mm", "slip_defined"))
    set_node_values(fa, acc, lv.n_nodes)
    set_node_values(fn, net, lv.n_nodes)
    set_node_values(fd, defined.astype(float), lv.n_nodes)
    return SlipFields(fa, fn, fd)


@dataclass
class ContactState:
    state: fem.Function  # -1 pressure, +1 tension, 0 no contact (wet compression moulding paper, Fig. 5)
    pressure: fem.Function  # MPa, > 0 compressive, < 0 tensile


def contact_state_values(pressure: np.ndarray, tolerance: float = 1e-9) -> np.ndarray:
    p = np.asarray(pressure, dtype=float)
    return np.where(p > tolerance, -1.0, np.where(p < -tolerance, 1.0, 0.0))


def contact_state(model, tolerance: float = 1e-9) -> ContactState:
    """Ply-ply contact state and pressure per slave node as of the last ``model.accept()``.

    tolerance: |p| (MPa) below which a node counts as out of contact.
    """
    lv = layers_of(model)
    p = np.zeros(lv.n_nodes)
    pc = getattr(model, "ply_contact", None)
    if pc is not None:
        p[:] = pc._p.x.array[: lv.n_nodes]  # stored by PlyContact.record() (called in accept)
    fs, fp = function(model, "ply_contact_state", "P1"), function(model, "ply_contact_pressure_MPa", "P1")
    set_node_values(fp, p, lv.n_nodes)
    set_node_values(fs, contact_state_values(p, tolerance), lv.n_nodes)
    return ContactState(fs, fp)


# ============================================================================ per-ply figures
def layer_statistics(model, *, gap_threshold: float = 0.25, compression_threshold: float = -0.10,
                     vf0: float = 0.6, vf_max: float = VF_MAX, law: str = "compaction",
                     state: CellState | None = None) -> list[dict]:
    """Per ply: max / area-weighted mean |shear| (deg), gap / compression area (% of the
    deformed ply area, either family flagged), thickness and Vf range, max accumulated and net
    slip (mm, None for a ply without slave nodes), contact-state area shares of its nodes."""
    lv = layers_of(model)
    state = state or cell_state(model)
    fl = combined_flag(flags_from_strain(state.transverse_strain, gap_threshold, compression_threshold,
                                         lv.cell_two_families))
    t, vf = thickness_vf_values(state.area_ratio, lv.thickness0[lv.cell_layer], vf0, vf_max, law)
    slip = interply_slip(model)
    cs = contact_state(model)
    n = lv.n_nodes
    acc, net, dfd = slip.accumulated.x.array[:n], slip.net.x.array[:n], slip.defined.x.array[:n] > 0.5
    st = cs.state.x.array[:n]
    pc = getattr(model, "ply_contact", None)
    is_slave = np.zeros(n, dtype=bool)
    if pc is not None:
        is_slave[pc.slaves] = True
    out = []
    for k in range(lv.n_layers):
        cells = lv.owned_cells(k)
        A = state.area[cells]
        A_tot = lv.sum(A.sum())
        g = np.abs(state.shear_deg[cells])
        nodes = lv.owned_nodes(k)
        sl = nodes[is_slave[nodes]]
        n_sl = lv.sum(sl.size)
        row = {
            "ply": lv.names[k],
            "area_mm2": A_tot,
            "shear_max_deg": lv.max(g.max(initial=0.0)),
            "shear_mean_deg": lv.sum((A * g).sum()) / A_tot if A_tot > 0 else 0.0,
            "gap_area_percent": 100.0 * lv.sum(A[fl[cells] > 0].sum()) / A_tot if A_tot > 0 else 0.0,
            "compression_area_percent": 100.0 * lv.sum(A[fl[cells] < 0].sum()) / A_tot if A_tot > 0 else 0.0,
            "thickness_min_mm": lv.min(t[cells].min(initial=np.inf)),
            "thickness_max_mm": lv.max(t[cells].max(initial=-np.inf)),
            "vf_min": lv.min(vf[cells].min(initial=np.inf)),
            "vf_max": lv.max(vf[cells].max(initial=-np.inf)),
            "slip_accumulated_max_mm": lv.max(acc[sl].max(initial=0.0)) if n_sl > 0 else None,
            "slip_net_max_mm": lv.max(net[sl][dfd[sl]].max(initial=0.0)) if n_sl > 0 else None,
            "contact_pressure_nodes_percent": 100.0 * lv.sum((st[sl] < 0).sum()) / n_sl if n_sl > 0 else None,
            "contact_tension_nodes_percent": 100.0 * lv.sum((st[sl] > 0).sum()) / n_sl if n_sl > 0 else None,
        }
        out.append(row)
    return out


def all_fields(model, *, gap_threshold: float = 0.25, compression_threshold: float = -0.10, vf0: float = 0.6,
               vf_max: float = VF_MAX, law: str = "compaction") -> dict[str, fem.Function]:
    """Every field of this module at the current state, by name (one kinematics evaluation)."""
    state = cell_state(model)
    out = {"shear_angle_deg": shear_angle(model, state)}
    f1, f2 = fibre_directions(model, state)
    out["fibre1_direction"], out["fibre2_direction"] = f1, f2
    ts = transverse_strain(model, gap_threshold, compression_threshold, state)
    for i in range(2):
        out[f"transverse_strain{i + 1}"] = ts.strain[i]
        out[f"transverse_flag{i + 1}"] = ts.flag[i]
    out["transverse_flag"] = ts.combined
    out["thickness_mm"], out["fibre_volume_fraction"] = thickness_and_vf(model, vf0, vf_max, law, state)
    ar = function(model, "area_ratio")
    set_cell_values(ar, state.area_ratio)
    out["area_ratio"] = ar
    slip = interply_slip(model)
    out["slip_accumulated_mm"], out["slip_net_mm"], out["slip_defined"] = slip.accumulated, slip.net, slip.defined
    cs = contact_state(model)
    out["ply_contact_state"], out["ply_contact_pressure_MPa"] = cs.state, cs.pressure
    return out
