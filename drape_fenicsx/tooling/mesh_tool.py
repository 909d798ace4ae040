"""Tools given as triangulated surfaces (STL and other meshio formats, or in memory).

Real tools come from CAD as triangulations. ``TriangulatedShape`` turns one into a signed
distance the contact forms can use:

* closest point: a cKDTree on the triangle centroids proposes candidates, the exact
  point-triangle projection (Ericson, Real-Time Collision Detection, 5.1.5) decides. A
  point whose best candidate lies within ``exact_within_mm`` is then checked against every
  triangle whose centroid is closer than (best distance + largest centroid-vertex
  distance), so the closest point is exact there; farther away (no contact possible) the
  best of the k nearest centroids is kept.
* sign: the angle-weighted pseudo-normal of the closest feature (face, edge or vertex;
  Baerentzen and Aanaes, IEEE TVCG 2005) - on a consistently oriented surface its dot
  product with x - x_c has the sign of the true signed distance, also in the edge and
  vertex regions where the face normal alone would be wrong.
* normal (the contact direction), two choices:
  ``normals="smooth"`` (default) - a partition-of-unity blend of the vertex pseudo-normals
  around x (Wendland weights over 2 x the longest edge + |d|). It is continuous in x, so
  the contact force has no jumps where the closest point jumps (concave edges, including
  the small folds every tessellation of a curved tool has) and it follows the smooth
  surface the facets were cut from. ``normals="exact"`` - the gradient of the exact
  distance, sign (x - x_c) / |x - x_c| (the pseudo-normal on the surface); it jumps at
  concave edges, and Newton then stalls (seen on tessellated spheres, see the tests).

In the forms, ``sdf(x) = n . (x - x_a)`` with the anchor x_a = x_node - d n (d the exact
signed distance of the node) and n stored as P1 vector Functions on the ply space
(``bind``), refreshed at the current node positions before every assembly
(``update_fields``, called by ``FormingModel.update_tool_fields``). At the nodes - where
contact and friction are integrated (vertex rule) - the value is the exact signed
distance to the triangulation; with exact normals the anchor is the closest point
itself. The derivative is n with the fields frozen (the change of the fields with the
node position is left out of the Jacobian: Newton converges linearly in the last digits
when a node slides across facets).

Orientation: faces are re-oriented consistently across shared edges. A closed surface is
then turned so its normals point outward (positive enclosed volume); the tool is the
enclosed solid. An open surface (a die face) keeps the orientation of its first triangle
(as in the file); its normals must point towards the ply, ``flip=True`` reverses them. A
point beyond the border of an open surface takes the distance to the border, signed by
the border's face normal: give open tool surfaces a margin beyond the blank.

``tessellate`` writes any analytic ``Shape`` as a triangulation (marching tetrahedra on
its numpy sdf, vertices projected onto the zero level set), so analytic and STL versions
of the same tool can be compared; ``chord_error`` measures how far the facets lie from
the analytic surface. Units mm.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import ufl

from drape_fenicsx.tools import Shape

# feature codes of the point-triangle projection
_FACE, _VA, _VB, _VC, _EAB, _EBC, _ECA = range(7)


# ----------------------------------------------------------------------------- geometry kernels
def _dot(a, b):
    return np.einsum("ij,ij->i", a, b)


def closest_point_on_triangles(p, a, b, c):
    """Closest points of p (M, 3) on triangles (a, b, c) (each (M, 3)) and the feature code.

    Vectorised Voronoi-region test; codes: 0 face, 1-3 vertex a/b/c, 4-6 edge ab/bc/ca.
    """
    ab, ac = b - a, c - a
    ap, bp, cp_ = p - a, p - b, p - c
    d1, d2 = _dot(ab, ap), _dot(ac, ap)
    d3, d4 = _dot(ab, bp), _dot(ac, bp)
    d5, d6 = _dot(ab, cp_), _dot(ac, cp_)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    out = np.empty_like(p)
    code = np.full(len(p), -1, dtype=np.int8)
    todo = np.ones(len(p), dtype=bool)

    def take(mask, points, c_):
        m = mask & todo
        out[m] = points[m] if points.ndim == 2 else points
        code[m] = c_
        todo[m] = False

    take((d1 <= 0) & (d2 <= 0), a, _VA)
    take((d3 >= 0) & (d4 <= d3), b, _VB)
    with np.errstate(divide="ignore", invalid="ignore"):
        m = (vc <= 0) & (d1 >= 0) & (d3 <= 0) & todo
        v = d1[m] / (d1[m] - d3[m])
        out[m] = a[m] + v[:, None] * ab[m]
        code[m] = _EAB
        todo[m] = False
        take((d6 >= 0) & (d5 <= d6), c, _VC)
        m = (vb <= 0) & (d2 >= 0) & (d6 <= 0) & todo
        w = d2[m] / (d2[m] - d6[m])
        out[m] = a[m] + w[:, None] * ac[m]
        code[m] = _ECA
        todo[m] = False
        m = (va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0) & todo
        w = (d4[m] - d3[m]) / ((d4[m] - d3[m]) + (d5[m] - d6[m]))
        out[m] = b[m] + w[:, None] * (c[m] - b[m])
        code[m] = _EBC
        todo[m] = False
        m = todo
        denom = 1.0 / (va[m] + vb[m] + vc[m])
        v, w = vb[m] * denom, vc[m] * denom
        out[m] = a[m] + v[:, None] * ab[m] + w[:, None] * ac[m]
        code[m] = _FACE
    return out, code


SURFACE_ALLOWED = ("a triangle surface with finite coordinates, at least one triangle of non-zero area, "
                   "every edge shared by at most two triangles (manifold) and an orientable surface; "
                   "duplicate vertices, degenerate and inverted triangles are repaired")


def _read_surface_file(path):
    """meshio.read of a tool surface. On a broken file (NaN or huge coordinates) meshio's own
    arithmetic (the STL normals) warns; check_surface then names what is wrong, and that
    CaseError, not numpy's warning, is what the user should see."""
    import meshio

    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        return meshio.read(path)


def check_surface(points, triangles, name: str = "triangulated tool"):
    """Validate a triangle soup before it becomes a tool; returns the repaired (points, triangles).

    Raises ValueError (naming the first problem and ``SURFACE_ALLOWED``) for non-finite or
    out-of-range data, an empty surface, non-manifold edges and non-orientable surfaces.
    Duplicate vertices are welded, degenerate triangles dropped and inverted ones re-oriented.
    """
    pts = np.asarray(points, dtype=float)
    tris = np.asarray(triangles)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0:
        raise ValueError(f"{name}: points have shape {pts.shape}, expected (n, 3) (allowed: {SURFACE_ALLOWED})")
    if tris.ndim != 2 or tris.shape[1] != 3 or len(tris) == 0:
        raise ValueError(f"{name}: no triangles (allowed: {SURFACE_ALLOWED})")
    if not np.issubdtype(tris.dtype, np.integer) or tris.min() < 0 or tris.max() >= len(pts):
        raise ValueError(f"{name}: triangle vertex indices outside 0..{len(pts) - 1} (allowed: {SURFACE_ALLOWED})")
    used = np.unique(tris)
    bad = used[~np.isfinite(pts[used]).all(axis=1)]
    if bad.size:
        raise ValueError(f"{name}: vertex {int(bad[0])} has a non-finite coordinate {pts[bad[0]].tolist()} "
                         f"(allowed: {SURFACE_ALLOWED})")
    pts = pts[used]
    tris = np.searchsorted(used, tris)
    pts, tris = weld(pts, tris)
    if len(tris) == 0:
        raise ValueError(f"{name}: every triangle is degenerate (zero area) (allowed: {SURFACE_ALLOWED})")
    try:
        tris, _ = orient(pts, tris)
    except ValueError as err:
        raise ValueError(f"{err} (allowed: {SURFACE_ALLOWED})") from None
    return pts, tris


def weld(points, triangles, tol=None):
    """Merge coincident vertices (STL stores every triangle's corners separately)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    points = np.asarray(points, dtype=float)
    triangles = np.asarray(triangles, dtype=np.int64)
    if tol is None:
        tol = 1e-7 * max(np.ptp(points, axis=0).max(), 1e-12)
    pairs = cKDTree(points).query_pairs(tol, output_type="ndarray")
    n = len(points)
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])) if len(pairs) else
                       (np.zeros(0), (np.zeros(0, int), np.zeros(0, int))), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    first = np.full(label.max() + 1, -1)
    first[label[::-1]] = np.arange(n)[::-1]  # representative: lowest index of each cluster
    used, inverse = np.unique(label, return_inverse=True)
    new_points = points[first[used]]
    new_tris = inverse[triangles]
    # drop triangles that collapsed (two corners welded) or have no area
    area2 = np.linalg.norm(np.cross(new_points[new_tris[:, 1]] - new_points[new_tris[:, 0]],
                                    new_points[new_tris[:, 2]] - new_points[new_tris[:, 0]]), axis=1)
    ok = (new_tris[:, 0] != new_tris[:, 1]) & (new_tris[:, 1] != new_tris[:, 2]) & (new_tris[:, 2] != new_tris[:, 0])
    ok &= area2 > 1e-14 * max(area2.max(initial=0.0), 1e-300)
    return new_points, new_tris[ok]


def _edges(triangles):
    """Directed edges (3T, 2), their undirected ids (3T,) and the number of undirected edges."""
    directed = np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]])
    lo, hi = directed.min(axis=1), directed.max(axis=1)
    key = lo.astype(np.int64) * (int(triangles.max()) + 1) + hi  # 1D keys: much faster than unique rows
    _, edge_id, counts = np.unique(key, return_inverse=True, return_counts=True)
    return directed, edge_id.ravel(), counts


def orient(points, triangles):
    """Consistent orientation per connected component; closed components outward.

    Returns (triangles, closed) where closed tells whether every edge has two faces.
    Raises ValueError for non-manifold edges (> 2 faces) and non-orientable surfaces.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import breadth_first_order, connected_components

    tris = np.array(triangles, dtype=np.int64)
    T = len(tris)
    directed, edge_id, counts = _edges(tris)
    if (counts > 2).any():
        raise ValueError(f"triangulated tool: {int((counts > 2).sum())} edges are shared by more than two "
                         "triangles (non-manifold surface)")
    face = np.tile(np.arange(T), 3)
    order = np.argsort(edge_id, kind="stable")
    e_sorted = edge_id[order]
    first = np.flatnonzero(np.r_[True, e_sorted[1:] != e_sorted[:-1]])
    two = first[counts[e_sorted[first]] == 2]
    i, j = order[two], order[two + 1]  # the two half-edges of every interior edge
    f, g = face[i], face[j]
    # the same direction in both faces: one of them must be reversed
    inconsistent = (directed[i, 0] == directed[j, 0]).astype(np.int8)
    adj = coo_matrix((np.ones(2 * len(f)), (np.r_[f, g], np.r_[g, f])), shape=(T, T)).tocsr()
    flag = coo_matrix((np.r_[inconsistent, inconsistent] + 1, (np.r_[f, g], np.r_[g, f])), shape=(T, T)).tocsr()
    ncomp, comp = connected_components(adj, directed=False)
    flip = np.zeros(T, dtype=np.int8)
    roots = np.unique(comp, return_index=True)[1]
    for root in roots:
        nodes, pred = breadth_first_order(adj, int(root), directed=False, return_predecessors=True)
        child = nodes[1:]
        inc = (np.asarray(flag[pred[child], child]).ravel() - 1).astype(np.int8).tolist()
        fl = {int(root): 0}
        for node, p, i_ in zip(child.tolist(), pred[child].tolist(), inc):  # BFS order: parent first
            fl[node] = fl[p] ^ i_
        flip[list(fl)] = list(fl.values())
    tris[flip == 1] = tris[flip == 1][:, ::-1]
    directed, edge_id, counts = _edges(tris)
    d_sorted = directed[np.argsort(edge_id, kind="stable")]
    e_sorted = np.sort(edge_id)
    pair = np.flatnonzero(e_sorted[1:] == e_sorted[:-1])
    if (d_sorted[pair, 0] == d_sorted[pair + 1, 0]).any():
        raise ValueError("triangulated tool: the surface is not orientable")
    boundary_faces = np.tile(np.arange(T), 3)[counts[edge_id] == 1]
    closed_comp = np.ones(ncomp, dtype=bool)
    closed_comp[np.unique(comp[boundary_faces])] = False
    a, b, c = points[tris[:, 0]], points[tris[:, 1]], points[tris[:, 2]]
    vol = np.bincount(comp, weights=_dot(a, np.cross(b, c)) / 6.0, minlength=ncomp)
    reverse = closed_comp & (vol < 0)
    tris[reverse[comp]] = tris[reverse[comp]][:, ::-1]
    return tris, bool(closed_comp.all())


# ----------------------------------------------------------------------------- the shape
class TriangulatedShape(Shape):
    """Signed distance to a triangulated surface (see the module docstring).

    Args:
        points: (P, 3) vertex coordinates, mm.
        triangles: (T, 3) vertex indices.
        flip: reverse the orientation after it has been made consistent (open surfaces:
            normals must point towards the ply; closed: the tool becomes the outside).
        exact_within_mm: points closer than this get the exact closest point (see module
            docstring); beyond, the best of the ``k`` nearest centroids.
        k: number of centroid candidates of the first search.
        normals: "smooth" (default) or "exact", see the module docstring.
        name: label for messages.
    """

    def __init__(self, points, triangles, flip: bool = False, exact_within_mm: float = 5.0, k: int = 12,
                 normals: str = "smooth", name: str = "triangulated tool"):
        from scipy.spatial import cKDTree

        if normals not in ("smooth", "exact"):
            raise ValueError(f"{name}: normals must be 'smooth' or 'exact'")
        self.normals = normals

        points, triangles = check_surface(points, triangles, name)  # weld, drop degenerate, orient
        triangles, self.closed = orient(points, triangles)
        if flip:
            triangles = triangles[:, ::-1].copy()
        self.points, self.triangles = points, triangles
        self.flip, self.name = bool(flip), name
        self.exact_within = float(exact_within_mm)
        self.k = int(min(k, len(triangles)))
        a, b, c = (points[triangles[:, i]] for i in range(3))
        self._abc = (a, b, c)
        cross = np.cross(b - a, c - a)
        self.face_normals = cross / np.linalg.norm(cross, axis=1)[:, None]
        self.centroids = (a + b + c) / 3.0
        self.rmax = float(np.max([np.linalg.norm(v - self.centroids, axis=1).max() for v in (a, b, c)]))
        self.tree = cKDTree(self.centroids)
        self.vertex_tree = cKDTree(points)
        edge_len = np.linalg.norm(np.concatenate([b - a, c - b, a - c]), axis=1)
        self.blend_radius = 2.0 * float(edge_len.max())
        self.scale = float(np.ptp(points, axis=0).max())
        self._pseudo_normals()
        self.anchor = None
        self.normal = None
        self._V = None

    # ------------------------------------------------------------------ construction helpers
    @staticmethod
    def check_file(path, scale: float = 1.0):
        """Read and validate a surface file (``check_surface``) without building the search trees."""
        path = Path(path)
        try:
            mesh = _read_surface_file(path)
        except Exception as err:  # noqa: BLE001
            raise ValueError(f"not a readable surface mesh ({type(err).__name__}: {err})") from None
        tris = [c.data for c in mesh.cells if c.type == "triangle"]
        if not tris:
            raise ValueError(f"holds no triangles (allowed: {SURFACE_ALLOWED})")
        return check_surface(np.asarray(mesh.points, dtype=float)[:, :3] * float(scale), np.concatenate(tris),
                             path.name)

    @classmethod
    def from_file(cls, path, flip: bool = False, scale: float = 1.0, **kwargs) -> "TriangulatedShape":
        """Read a surface mesh with meshio (STL, OBJ, PLY, Gmsh .msh ...); scale: file units -> mm."""
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"triangulated tool: file {str(path)!r} not found")
        try:
            mesh = _read_surface_file(path)
        except Exception as err:  # noqa: BLE001  (meshio raises many kinds for a broken file)
            raise ValueError(f"triangulated tool: {str(path)!r} is not a readable surface mesh "
                             f"({type(err).__name__}: {err})") from None
        tris = [c.data for c in mesh.cells if c.type == "triangle"]
        if not tris:
            raise ValueError(f"triangulated tool: {str(path)!r} holds no triangles")
        kwargs.setdefault("name", path.name)
        return cls(np.asarray(mesh.points, dtype=float)[:, :3] * float(scale), np.concatenate(tris), flip=flip,
                   **kwargs)

    def write(self, path, binary: bool = True):
        write_stl(path, self.points, self.triangles, binary=binary)

    def _pseudo_normals(self):
        P, tris, nf = self.points, self.triangles, self.face_normals
        T = len(tris)
        # vertex: incident face normals weighted by the face angle at the vertex
        vn = np.zeros_like(P)
        for k in range(3):
            i, j, l = tris[:, k], tris[:, (k + 1) % 3], tris[:, (k + 2) % 3]
            e1, e2 = P[j] - P[i], P[l] - P[i]
            cosang = _dot(e1, e2) / (np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1))
            np.add.at(vn, i, np.arccos(np.clip(cosang, -1.0, 1.0))[:, None] * nf)
        self.vertex_normals = vn / np.maximum(np.linalg.norm(vn, axis=1), 1e-300)[:, None]
        # edge: sum of the (one or two) adjacent face normals
        _, edge_id, _ = _edges(tris)
        en = np.zeros((edge_id.max() + 1, 3))
        np.add.at(en, edge_id, np.tile(nf, (3, 1)))
        length = np.linalg.norm(en, axis=1)
        en /= np.maximum(length, 1e-300)[:, None]
        en = en[edge_id].reshape(3, T, 3)  # [ab, bc, ca] x faces
        folded = (length < 1e-12)[edge_id].reshape(3, T)  # two faces folded flat onto each other
        en[folded] = np.broadcast_to(nf, (3, T, 3))[folded]
        self.edge_normals_per_face = en

    def _feature_normal(self, face, code):
        out = self.face_normals[face].copy()
        vn, en, tris = self.vertex_normals, self.edge_normals_per_face, self.triangles
        for c_, k in ((_VA, 0), (_VB, 1), (_VC, 2)):
            m = code == c_
            out[m] = vn[tris[face[m], k]]
        for c_, k in ((_EAB, 0), (_EBC, 1), (_ECA, 2)):
            m = code == c_
            out[m] = en[k, face[m]]
        return out

    # ------------------------------------------------------------------ queries
    def _project(self, x, faces):
        a, b, c = self._abc
        cp, code = closest_point_on_triangles(x, a[faces], b[faces], c[faces])
        return cp, code, np.linalg.norm(x - cp, axis=1)

    def closest(self, x):
        """Closest points (N, 3), contact normals (N, 3, see ``normals``), signed distances (N,)."""
        x = np.ascontiguousarray(x, dtype=float).reshape(-1, 3)
        N = len(x)
        if N == 0:
            return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0)
        k = self.k
        _, cand = self.tree.query(x, k=k)
        cand = np.asarray(cand).reshape(N, k)
        rows = np.repeat(np.arange(N), k)
        cp, code, d = self._project(x[rows], cand.ravel())
        best = np.argmin(d.reshape(N, k), axis=1)
        sel = np.arange(N) * k + best
        face, cpt, cod, dist = cand.ravel()[sel], cp[sel], code[sel], d[sel]
        # exact search near the surface: every triangle that could be closer than the best so far
        near = np.flatnonzero(dist < self.exact_within)
        if near.size:
            balls = self.tree.query_ball_point(x[near], dist[near] + self.rmax + 1e-12)
            lens = np.fromiter((len(bl) for bl in balls), dtype=np.int64, count=near.size)
            if lens.sum():
                rows = np.repeat(near, lens)
                faces = np.concatenate([np.asarray(bl, dtype=np.int64) for bl in balls])
                cp2, code2, d2 = self._project(x[rows], faces)
                order = np.lexsort((d2, rows))
                rows_o = rows[order]
                first = order[np.r_[True, rows_o[1:] != rows_o[:-1]]]
                r = rows[first]
                better = d2[first] < dist[r]
                r, f = r[better], first[better]
                face[r], cpt[r], cod[r], dist[r] = faces[f], cp2[f], code2[f], d2[f]
        pn = self._feature_normal(face, cod)
        diff = x - cpt
        side = _dot(pn, diff)
        sign = np.where(side < 0.0, -1.0, 1.0)
        if self.normals == "smooth":
            n = self._smooth_normal(face, cpt)
            near = np.flatnonzero(dist < self.exact_within)
            if near.size:
                n[near] = self._blended_normal(x[near], dist[near], n[near])
        else:
            on_surface = dist <= 1e-9 * max(self.scale, 1.0)
            with np.errstate(invalid="ignore", divide="ignore"):
                n = np.where(on_surface[:, None], pn, sign[:, None] * diff / dist[:, None])
        return cpt, n, sign * dist

    def _smooth_normal(self, face, cp):
        """Vertex pseudo-normals interpolated linearly (barycentric) at the closest point."""
        a, b, c = (v[face] for v in self._abc)
        v0, v1, v2 = b - a, c - a, cp - a
        d00, d01, d11 = _dot(v0, v0), _dot(v0, v1), _dot(v1, v1)
        d20, d21 = _dot(v2, v0), _dot(v2, v1)
        den = d00 * d11 - d01 * d01
        lb = np.clip((d11 * d20 - d01 * d21) / den, 0.0, 1.0)
        lc = np.clip((d00 * d21 - d01 * d20) / den, 0.0, 1.0)
        la = np.clip(1.0 - lb - lc, 0.0, 1.0)
        vn, tris = self.vertex_normals, self.triangles[face]
        n = la[:, None] * vn[tris[:, 0]] + lb[:, None] * vn[tris[:, 1]] + lc[:, None] * vn[tris[:, 2]]
        return n / np.linalg.norm(n, axis=1)[:, None]

    def _blended_normal(self, x, dist, fallback):
        """Partition-of-unity blend of the vertex pseudo-normals around x (continuous in x).

        Wendland weights (1 - q)^4 (4 q + 1), q = |x - x_v| / r with r = r0 + |d|: r varies
        continuously with x and always reaches the vertices of the closest triangle, so the
        normal has no jumps - also where the closest point jumps (concave edges).
        """
        r = self.blend_radius + dist
        balls = self.vertex_tree.query_ball_point(x, r)
        lens = np.fromiter((len(bl) for bl in balls), dtype=np.int64, count=len(x))
        rows = np.repeat(np.arange(len(x)), lens)
        verts = np.concatenate([np.asarray(bl, dtype=np.int64) for bl in balls]) if lens.sum() else \
            np.zeros(0, dtype=np.int64)
        q = np.linalg.norm(x[rows] - self.points[verts], axis=1) / r[rows]
        w = np.clip(1.0 - q, 0.0, None) ** 4 * (4.0 * q + 1.0)
        n = np.zeros_like(x)
        np.add.at(n, rows, w[:, None] * self.vertex_normals[verts])
        length = np.linalg.norm(n, axis=1)
        ok = length > 1e-6 * np.maximum(np.bincount(rows, weights=w, minlength=len(x)), 1e-300)
        out = fallback.copy()
        out[ok] = n[ok] / length[ok, None]
        return out

    def anchors(self, x):
        """Anchor points x - d n, unit normals n and signed distances d at the points x.

        n . (x - anchor) = d exactly; with ``normals="exact"`` the anchor is the closest point.
        """
        x = np.ascontiguousarray(x, dtype=float).reshape(-1, 3)
        _, n, d = self.closest(x)
        return x - d[:, None] * n, n, d

    def sdf_numpy(self, x):
        return self.closest(np.asarray(x, dtype=float))[2]

    # ------------------------------------------------------------------ fields for the forms
    def bind(self, V):
        """Create the anchor-point and normal fields (P1 vectors on the ply space V)."""
        from dolfinx import fem

        if self._V is not None and self._V is not V:
            raise RuntimeError(f"{self.name}: already bound to another function space (one model per shape "
                               "instance: build a new TriangulatedShape for a second model)")
        if self._V is None:
            self._V = V
            self.anchor = fem.Function(V, name="tool_anchor_point")
            self.normal = fem.Function(V, name="tool_normal")
            self.normal.x.array.reshape(-1, 3)[:, 2] = 1.0  # any unit vector until the first update

    def update_fields(self, points):
        """Anchors and normals at the nodes (points: (N_local+ghost, 3) in the tool frame)."""
        if self._V is None:
            raise RuntimeError(f"{self.name}: bind(V) must be called before update_fields")
        anchor, n, _ = self.anchors(points)
        self.anchor.x.array[:] = anchor.ravel()
        self.normal.x.array[:] = n.ravel()

    def sdf(self, x):
        if self.normal is None:
            raise RuntimeError(f"{self.name}: the UFL distance needs nodal fields; bind(V) first "
                               "(FormingModel does it for every tool)")
        return ufl.dot(self.normal, x - self.anchor)


# ----------------------------------------------------------------------------- STL output
def write_stl(path, points, triangles, binary: bool = True):
    """Write a triangulation (mm) as STL via meshio."""
    import meshio

    mesh = meshio.Mesh(np.asarray(points, dtype=float), [("triangle", np.asarray(triangles, dtype=np.int64))])
    meshio.write(str(path), mesh, file_format="stl", binary=binary)


# ----------------------------------------------------------------------------- tessellation
# six tetrahedra of a cube along its main diagonal (corner index = dx + 2 dy + 4 dz); the
# same split in every cube makes neighbouring faces match, so the surface is watertight
_KUHN = np.array([[0, 1, 3, 7], [0, 1, 5, 7], [0, 2, 3, 7], [0, 2, 6, 7], [0, 4, 5, 7], [0, 4, 6, 7]])
_TET_EDGES = np.array([[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]])


def _case_table():
    """For each of the 16 sign patterns of a tetrahedron: triangles as triples of tet edges."""
    edge_index = {tuple(e): k for k, e in enumerate(_TET_EDGES.tolist())}

    def e(i, j):
        return edge_index[(min(i, j), max(i, j))]

    table = []
    for pattern in range(16):
        pos = [v for v in range(4) if pattern >> v & 1]
        neg = [v for v in range(4) if not pattern >> v & 1]
        if len(pos) in (0, 4):
            table.append([])
        elif len(pos) in (1, 3):
            lone, others = (pos[0], neg) if len(pos) == 1 else (neg[0], pos)
            table.append([[e(lone, o) for o in others]])
        else:
            (i, j), (k, l) = pos, neg
            table.append([[e(i, k), e(i, l), e(j, l)], [e(i, k), e(j, l), e(j, k)]])
    return table


def tessellate(shape: Shape, bounds, h: float, project: bool = True, close: bool = True,
               smooth_iterations: int = 6):
    """Triangulate the surface sdf = 0 of ``shape`` inside ``bounds`` with grid spacing h (mm).

    Marching tetrahedra on a regular grid (six tetrahedra per cube), vertices projected onto
    the zero level set of ``sdf_numpy`` by three Newton steps with a central-difference
    gradient, so the vertices lie on the analytic surface and the facets are chords of it
    (chord error at most R - sqrt(R^2 - rho^2) ~ rho^2 / (2 R) for circumradius rho and
    curvature radius R, i.e. e^2 / (6 R) for equilateral facets of edge e; measure it with
    ``chord_error``). Then ``smooth_iterations`` rounds of edge flips towards the
    better chord (``improve_by_flips``) and tangential relaxation with re-projection
    (``relax``) turn the marching-tetrahedra slivers into usable triangles (the facet
    normals follow the surface). With ``close`` the nodes on the border of ``bounds`` count
    as outside, so a solid cut by the box gets flat caps just inside the box (those cap
    vertices are not projected); the result is then a closed surface.

    Returns (points (P, 3), triangles (T, 3)) with normals towards sdf > 0 (outward).
    """
    lo, hi = np.asarray(bounds[0], dtype=float), np.asarray(bounds[1], dtype=float)
    n = np.maximum(np.ceil((hi - lo) / h).astype(int), 1) + 1
    axes = [np.linspace(lo[i], hi[i], n[i]) for i in range(3)]
    X = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    phi = shape.sdf_numpy(X)
    phi = np.where(phi == 0.0, 1e-12 * h, phi)  # no vertex exactly on the surface
    forced = np.zeros(n, dtype=bool)
    if close:
        forced[[0, -1], :, :] = forced[:, [0, -1], :] = forced[:, :, [0, -1]] = True
        forced = forced.ravel()
        phi = np.where(forced, np.abs(phi) + h, phi)
    else:
        forced = forced.ravel()
    idx = np.arange(n.prod()).reshape(n)
    corners = np.stack([idx[dx:n[0] - 1 + dx, dy:n[1] - 1 + dy, dz:n[2] - 1 + dz].ravel()
                        for dz in (0, 1) for dy in (0, 1) for dx in (0, 1)], axis=1)
    tets = corners[:, _KUHN].reshape(-1, 4)
    pos = phi[tets] > 0
    pattern = (pos * (1 << np.arange(4))).sum(axis=1)
    table = _case_table()
    tri_edges, tri_tet = [], []
    for pat in range(1, 15):
        sel = np.flatnonzero(pattern == pat)
        for tri in table[pat]:
            tri_edges.append(np.repeat(np.asarray(tri)[None, :], sel.size, axis=0))
            tri_tet.append(sel)
    tri_edges, tri_tet = np.concatenate(tri_edges), np.concatenate(tri_tet)
    ends = tets[tri_tet[:, None, None], _TET_EDGES[tri_edges]]  # (T, 3, 2) grid nodes of each edge
    key = np.sort(ends, axis=2)
    flat_key = key[..., 0].astype(np.int64) * n.prod() + key[..., 1]
    uniq, inverse = np.unique(flat_key.ravel(), return_inverse=True)
    i0, i1 = uniq // n.prod(), uniq % n.prod()
    t = phi[i0] / (phi[i0] - phi[i1])
    P = X[i0] + t[:, None] * (X[i1] - X[i0])
    triangles = inverse.reshape(-1, 3)
    # orient every triangle from the negative towards the positive corners of its tetrahedron
    tv = X[tets[tri_tet]]
    tp = pos[tri_tet]
    towards = (tv * tp[..., None]).sum(1) / tp.sum(1)[:, None] - (tv * ~tp[..., None]).sum(1) / (~tp).sum(1)[:, None]
    nrm = np.cross(P[triangles[:, 1]] - P[triangles[:, 0]], P[triangles[:, 2]] - P[triangles[:, 0]])
    wrong = _dot(nrm, towards) < 0
    triangles[wrong] = triangles[wrong][:, ::-1]
    if project:
        free = ~(forced[i0] | forced[i1])
        P[free] = project_to_surface(shape, P[free], h)
    P, triangles = weld(P, triangles, tol=1e-6 * h)
    if project:
        cap = np.abs(shape.sdf_numpy(P)) > 1e-6 * h  # cap vertices (not projected) stay as they are
        for _ in range(smooth_iterations):
            triangles = improve_by_flips(shape, P, triangles, tol=1e-9 * h, fixed=cap)
            P = relax(shape, P, triangles, h, cap)
        triangles = improve_by_flips(shape, P, triangles, tol=1e-9 * h, fixed=cap)
    return P, triangles


def _gradient(shape: Shape, x, eps):
    return np.stack([(shape.sdf_numpy(x + eps * e) - shape.sdf_numpy(x - eps * e)) / (2 * eps)
                     for e in np.eye(3)], axis=1)


def relax(shape: Shape, points, triangles, h: float, fixed=None, feature_angle_deg: float = 30.0):
    """One tangential umbrella smoothing step, then projection back onto sdf = 0.

    Marching tetrahedra leave slivers whose normals can be far off the surface normal.
    Every free vertex moves towards the mean of its neighbours within its tangent plane
    (normal from the sdf gradient) and is projected back. Vertices on sharp features (the
    sdf normal turns by more than ``feature_angle_deg`` to a neighbour) stay fixed, so
    edges of the tool keep their place.
    """
    P = np.array(points, dtype=float)
    tris = np.asarray(triangles)
    e = np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]])
    e = np.unique(np.sort(e, axis=1), axis=0)
    g = _gradient(shape, P, 1e-4 * h)
    n = g / np.maximum(np.linalg.norm(g, axis=1), 1e-300)[:, None]
    cosf = math.cos(math.radians(feature_angle_deg))
    sharp = _dot(n[e[:, 0]], n[e[:, 1]]) < cosf
    hold = np.zeros(len(P), dtype=bool) if fixed is None else np.array(fixed, dtype=bool)
    hold[e[sharp].ravel()] = True
    acc = np.zeros_like(P)
    cnt = np.zeros(len(P))
    for i, j in ((0, 1), (1, 0)):
        np.add.at(acc, e[:, i], P[e[:, j]])
        np.add.at(cnt, e[:, i], 1.0)
    move = acc / np.maximum(cnt, 1.0)[:, None] - P
    move -= _dot(move, n)[:, None] * n  # tangential part only
    free = ~hold & (cnt > 0)
    old = P.copy()
    P[free] = project_to_surface(shape, P[free] + 0.5 * move[free], h)

    def normals(X):
        return np.cross(X[tris[:, 1]] - X[tris[:, 0]], X[tris[:, 2]] - X[tris[:, 0]])

    n_old = normals(old)
    for _ in range(10):  # undo the moves that fold a triangle over
        bad = _dot(normals(P), n_old) <= 0.0
        if not bad.any():
            break
        back = np.unique(tris[bad].ravel())
        P[back] = old[back]
    return P


def improve_by_flips(shape: Shape, points, triangles, tol: float = 1e-12, max_passes: int = 10, fixed=None):
    """Flip edges towards the better chord of the analytic surface.

    For two triangles (a, b, c), (b, a, d) sharing the edge ab, the other diagonal cd is
    taken when its midpoint is closer to the surface sdf = 0 than the midpoint of ab - on a
    convex patch that is the locally convex choice, so marching-tetrahedra artefacts (folds
    that make a convex tool look concave, giving kinks in the distance) disappear; between
    equally good chords (flat parts) the Delaunay choice (opposite angles < pi) is taken.
    Orientation is kept; flips that would fold a triangle over or duplicate an edge are
    skipped, and so are edges touching a ``fixed`` vertex (caps off the analytic surface).
    Each pass evaluates the sdf for all edges at once and flips edges whose two triangles
    have not changed yet in that pass.
    """
    P = np.asarray(points, dtype=float)
    tris = np.array(triangles, dtype=np.int64)

    def angle(o, u, v):
        e1, e2 = P[u] - P[o], P[v] - P[o]
        cosang = _dot(e1, e2) / (np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1))
        return np.arccos(np.clip(cosang, -1.0, 1.0))

    for _ in range(max_passes):
        directed, edge_id, counts = _edges(tris)
        T = len(tris)
        face = np.tile(np.arange(T), 3)
        order = np.argsort(edge_id, kind="stable")
        es = edge_id[order]
        first = np.flatnonzero(np.r_[True, es[1:] != es[:-1]])
        two = first[counts[es[first]] == 2]
        h1, h2 = order[two], order[two + 1]
        f1, f2 = face[h1], face[h2]
        a, b = directed[h1, 0], directed[h1, 1]  # edge a -> b in f1, b -> a in f2
        c = tris[f1].sum(axis=1) - a - b
        d = tris[f2].sum(axis=1) - a - b
        e_old = np.abs(shape.sdf_numpy(0.5 * (P[a] + P[b])))
        e_new = np.abs(shape.sdf_numpy(0.5 * (P[c] + P[d])))
        delaunay = angle(c, a, b) + angle(d, a, b) > math.pi + 1e-9
        want = (e_new < e_old - tol) | ((np.abs(e_new - e_old) <= tol) & delaunay)
        n_old = np.cross(P[b] - P[a], P[c] - P[a]) + np.cross(P[a] - P[b], P[d] - P[b])
        n1 = np.cross(P[a] - P[c], P[d] - P[c])  # (c, a, d)
        n2 = np.cross(P[b] - P[d], P[c] - P[d])  # (d, b, c)
        want &= (_dot(n1, n_old) > 0) & (_dot(n2, n_old) > 0) & (c != d)
        want &= (np.linalg.norm(n1, axis=1) > 1e-12) & (np.linalg.norm(n2, axis=1) > 1e-12)
        if fixed is not None:
            want &= ~(fixed[a] | fixed[b] | fixed[c] | fixed[d])
        nv = int(tris.max()) + 1
        existing = set((directed.min(axis=1).astype(np.int64) * nv + directed.max(axis=1)).tolist())
        touched = np.zeros(T, dtype=bool)
        flips = 0
        for k in np.flatnonzero(want)[np.argsort(-(e_old - e_new)[want], kind="stable")]:
            if touched[f1[k]] or touched[f2[k]]:
                continue
            key = int(min(c[k], d[k])) * nv + int(max(c[k], d[k]))
            if key in existing:
                continue
            tris[f1[k]] = (c[k], a[k], d[k])
            tris[f2[k]] = (d[k], b[k], c[k])
            existing.add(key)
            touched[f1[k]] = touched[f2[k]] = True
            flips += 1
        if flips == 0:
            break
    return tris


def project_to_surface(shape: Shape, x, h: float, steps: int = 3):
    """Newton steps x <- x - phi grad(phi) / |grad(phi)|^2 (central differences, step 1e-4 h)."""
    x = np.array(x, dtype=float)
    eps = 1e-4 * h
    for _ in range(steps):
        phi = shape.sdf_numpy(x)
        g = _gradient(shape, x, eps)
        g2 = np.maximum(_dot(g, g), 1e-12)
        step = phi[:, None] * g / g2[:, None]
        # a vertex never moves by more than a cell (sharp edges, flat gradients)
        length = np.linalg.norm(step, axis=1)
        step *= np.minimum(1.0, h / np.maximum(length, 1e-300))[:, None]
        x -= step
    return x


def chord_error(shape: Shape, points, triangles, samples: int = 4) -> float:
    """Largest |sdf| of the analytic shape over points of every facet (mm).

    Samples the centroid, the edge midpoints and a barycentric grid of ``samples`` points
    per edge; for facets whose vertices lie on the surface this is the chord error.
    """
    a, b, c = (np.asarray(points)[np.asarray(triangles)[:, i]] for i in range(3))
    bary = [(i / samples, j / samples) for i in range(samples + 1) for j in range(samples + 1 - i)]
    bary += [(1 / 3, 1 / 3)]
    err = 0.0
    for u, v in bary:
        p = a + u * (b - a) + v * (c - a)
        err = max(err, float(np.abs(shape.sdf_numpy(p)).max()))
    return err


def tessellated_shape(shape: Shape, bounds, h: float, **kwargs) -> TriangulatedShape:
    """``TriangulatedShape`` of ``tessellate(shape, bounds, h)`` (closed by default)."""
    close = kwargs.pop("close", True)
    P, T = tessellate(shape, bounds, h, close=close)
    return TriangulatedShape(P, T, **kwargs)


def shape_to_stl(shape: Shape, path, bounds, h: float, binary: bool = True) -> tuple[int, float]:
    """Tessellate an analytic shape into an STL file; returns (triangles, chord error mm)."""
    P, T = tessellate(shape, bounds, h)
    write_stl(path, P, T, binary=binary)
    return len(T), chord_error(shape, P, T)
