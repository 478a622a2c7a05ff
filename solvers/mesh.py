"""Triangle-mesh geometry shared by every solver: validation, cached derived quantities.

`as_mesh` normalises dtypes once at the boundary; `MeshGeometry` computes areas, local
frames, the cotangent Laplacian, the gradient operator and boundary loops once and caches
them, so solvers ask for what they need instead of recomputing it (geometry-central style).
"""
from __future__ import annotations

from functools import cached_property

import numpy as np

from .errors import MeshError


def as_mesh(V, F) -> tuple[np.ndarray, np.ndarray]:
    """Validate and normalise a triangle mesh.

    Parameters
    ----------
    V : (n,3) array_like of float
    F : (m,3) array_like of int

    Returns
    -------
    V : (n,3) float64, C-contiguous
    F : (m,3) int64, C-contiguous
    """
    try:
        V = np.ascontiguousarray(V, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        raise MeshError(f"vertex positions must be an (n,3) array of numbers, got "
                        f"{type(V).__name__}") from None
    try:
        F = np.asarray(F)
    except (TypeError, ValueError, OverflowError):
        raise MeshError("faces must be an (m,3) array of vertex indices (equal-length rows "
                        "of integers)") from None
    if V.ndim != 2 or V.shape[1] != 3:
        raise MeshError(f"vertex array must have shape (n,3), got {V.shape}")
    if F.ndim != 2 or F.shape[1] != 3:
        raise MeshError(f"face array must have shape (m,3) (triangles), got {F.shape}")
    if len(F) == 0:
        raise MeshError("island has no faces")
    if F.dtype.kind not in "iu":       # np.issubdtype(F.dtype, np.integer), without its calls
        raise MeshError(f"face indices must be integers below 2**63, got {F.dtype}")
    # ufunc reductions, not the methods' Python wrappers (a microsecond each per island)
    if np.minimum.reduce(F, axis=None) < 0 or np.maximum.reduce(F, axis=None) >= len(V):
        outside = (F < 0) | (F >= len(V))
        f = int(np.flatnonzero(outside.any(axis=1))[0])
        raise MeshError(f"face {f} refers to vertex {int(F[f][outside[f]][0])}, which does not "
                        f"exist (the mesh has {len(V)} vertices, 0..{len(V) - 1}): fix the "
                        "face list")
    F = np.ascontiguousarray(F, dtype=np.int64)
    if not np.logical_and.reduce(np.isfinite(V), axis=None):
        from .errors import listing
        bad = np.flatnonzero(~np.isfinite(V).all(axis=1))
        raise MeshError(f"vertices {listing(bad.tolist())} have NaN or infinite positions "
                        f"(vertex {int(bad[0])} is at {tuple(map(float, V[bad[0]]))}): fix or "
                        "delete them")
    return V, F



def as_layout(V, F, UV) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`as_mesh` plus a layout of the island: UV (n,2) float64, checked finite and of the
    island's size. Raises MeshError naming what is wrong."""
    V, F = as_mesh(V, F)
    UV = np.asarray(UV, dtype=np.float64)
    if UV.shape != (len(V), 2):
        raise MeshError(f"UV array must have shape ({len(V)},2), got {UV.shape}")
    if not np.isfinite(UV).all():
        raise MeshError("UVs contain NaN or infinity")
    return V, F, UV


def locality_order(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(vertex order (n,), face order (m,)): a renumbering in which neighbours are close in
    memory. Vertices by the Morton (Z-order) code of their position on a 1024^3 grid of the
    bounding box, faces by their smallest renumbered corner (both stable). The per-face
    gathers and scatters of the solvers (sparse (m, n) products, z[F]) then hit the cache;
    a file's own order can be far from that (a decimated scan: neighbours 3e5 positions
    apart on average at 800k vertices).

    V : (n,3) float64, F : (m,3) int64 (validated, `as_mesh`). Vertex order[k] is the
    vertex numbered k; F renumbered is ``inverse[F[face_order]]`` with
    ``inverse[order] = arange(n)``.
    """
    low = V.min(axis=0)
    extent = float((V.max(axis=0) - low).max()) or 1.0
    q = np.minimum(((V - low) * (1023.0 / extent)).astype(np.int64), 1023)
    code = np.zeros(len(V), dtype=np.int64)
    for bit in range(10):
        for axis in range(3):
            code |= ((q[:, axis] >> bit) & 1) << (3 * bit + axis)
    order = np.argsort(code, kind="stable")
    inverse = np.empty_like(order)
    inverse[order] = np.arange(len(order))
    return order, np.argsort(inverse[F].min(axis=1), kind="stable")


def cross2(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """z component of the cross product of 2D vectors: a_x b_y - a_y b_x.

    Twice the signed area of the triangle (0, a, b), positive when b lies counter-clockwise
    of a. numpy 2 deprecates (and later releases remove) ``np.cross`` of 2-element vectors,
    and Blender 5.1+ ships numpy 2, so every 2D cross product goes through here; 3D ones keep
    ``np.cross``.

    Parameters
    ----------
    a, b : (..., 2) array_like of float, broadcast against each other

    Returns
    -------
    (...) float64
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def row_norms(X: np.ndarray) -> np.ndarray:
    """(k,) Euclidean norms of the rows of X (k,3): np.linalg.norm(X, axis=1) bit for bit
    (its sum of three squares runs in the same order), in a fifth of its time."""
    Q = X * X
    return np.sqrt(Q[:, 0] + Q[:, 1] + Q[:, 2])


# Edge counts below which `MeshGeometry._edge_pattern` transposes the edge list by a stable
# argsort rather than scipy's csr -> csc (measured: 4 against 52 us at 218 edges, 33 against
# 64 at 2400, 903 against 165 at 25k).
TRANSPOSE_SORT_BELOW = 4096


def compressed_matrix(fmt: str, data, indices, indptr, shape):
    """(n_rows, n_cols) scipy.sparse csr_matrix (fmt "csr") or csc_matrix ("csc") of arrays
    the caller built in canonical form: indptr (major + 1,) non-decreasing from 0, indices
    (nnz,) in range and sorted within each row (column), data (nnz,).

    The same object scipy's constructor makes of them (index arrays of its dtype, int32 while
    nnz and the shape fit; `has_sorted_indices` set), without its format check: the check
    scans every array and costs 20-40 us per matrix, most of a small island's set-up builds
    several. Falls back to the constructor when scipy's matrices carry other attributes
    than the ones set here (checked once against the constructor)."""
    import scipy.sparse as sp
    cls = sp.csr_matrix if fmt == "csr" else sp.csc_matrix
    itype = np.int32 if max(len(indices), *shape) < 2 ** 31 else np.int64
    indices = indices if indices.dtype == itype else indices.astype(itype)
    indptr = indptr if indptr.dtype == itype else indptr.astype(itype)
    if not _UNCHECKED_LAYOUT:
        A = cls((data, indices, indptr), shape=shape)
    else:
        A = cls.__new__(cls)
        A.__dict__.update(_shape=tuple(map(int, shape)), maxprint=_UNCHECKED_LAYOUT[0],
                          indices=indices, indptr=indptr, data=data)
    A.has_sorted_indices = True
    return A


def _unchecked_layout() -> tuple:
    """(maxprint,) when a csr/csc matrix made by scipy's constructor holds exactly the
    attributes `compressed_matrix` sets (as on scipy 1.11-1.17), else ()."""
    import scipy.sparse as sp
    try:
        for cls in (sp.csr_matrix, sp.csc_matrix):
            A = cls((np.ones(1), np.zeros(1, np.int32), np.array([0, 1], np.int32)),
                    shape=(1, 1))
            if set(vars(A)) != {"_shape", "maxprint", "indices", "indptr", "data"}:
                return ()
        return (A.maxprint,)
    except Exception:  # noqa: BLE001 - any other scipy: the constructor
        return ()


_UNCHECKED_LAYOUT = _unchecked_layout()


def _check_bowtie(out_degree: np.ndarray, in_degree: np.ndarray) -> None:
    """Raise for the first vertex with more than one boundary edge leaving or entering it.

    out_degree, in_degree : (n,) int boundary halfedges per tail / head vertex
    """
    bad = np.flatnonzero((out_degree > 1) | (in_degree > 1))
    if len(bad):
        _raise_bowtie(int(bad[0]), len(bad))


def _raise_bowtie(v: int, count: int = 1) -> None:
    more = f" ({count} such vertices)" if count > 1 else ""
    raise MeshError(f"vertex {v} is a non-manifold (bow-tie) vertex: faces around it meet only "
                    f"at the vertex, so the boundary is not a set of simple loops{more}; rip "
                    "the vertex apart or mark seams so that each fan is its own island")


class MeshGeometry:
    """Derived quantities of a triangle mesh, computed on first use and cached.

    Corner ``k`` of face ``f`` is vertex ``F[f, k]``; the edge *opposite* corner ``k`` runs
    from ``F[f, k+1]`` to ``F[f, k+2]`` (indices mod 3), in the face's orientation.
    """

    def __init__(self, V, F):
        self.V, self.F = as_mesh(V, F)
        self.n = len(self.V)
        self.m = len(self.F)
        self._factors: dict = {}

    # ------------------------------------------------------------------ per face
    @cached_property
    def edge_vectors(self) -> np.ndarray:
        """(m,3,3) float64: vector of the edge opposite each corner, along the orientation."""
        # corners gathered one column at a time by `take` into a preallocated block: the
        # same differences, a quarter of the time of V[F] and a stack of strided slices
        A, B, C = self.corner_positions
        E = np.empty((self.m, 3, 3))
        np.subtract(C, B, out=E[:, 0])
        np.subtract(A, C, out=E[:, 1])
        np.subtract(B, A, out=E[:, 2])
        return E

    @property
    def corner_positions(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Three (m,3) float64 contiguous arrays: the positions of corners 0, 1, 2 of every
        face (V[F[:, k]])."""
        Ft = np.ascontiguousarray(self.F.T)
        return tuple(self.V.take(Ft[k], axis=0) for k in range(3))

    @cached_property
    def face_normals_scaled(self) -> np.ndarray:
        """(m,3) float64: cross product of two edges = unit normal * 2 * area."""
        E = self.edge_vectors
        a, b = E[:, 2], -E[:, 1]
        # np.cross's own products and differences, component by component into one block
        # (np.cross moves axes and allocates per component: 40 % slower on small meshes)
        out = np.empty((self.m, 3))
        for k in range(3):
            i, j = (k + 1) % 3, (k + 2) % 3
            np.subtract(a[:, i] * b[:, j], a[:, j] * b[:, i], out=out[:, k])
        return out

    @cached_property
    def double_areas(self) -> np.ndarray:
        """(m,) float64: twice the area of each face."""
        return row_norms(self.face_normals_scaled)

    @cached_property
    def areas(self) -> np.ndarray:
        """(m,) float64 face areas."""
        return 0.5 * self.double_areas

    @cached_property
    def squared_edge_lengths(self) -> np.ndarray:
        """(m,3) float64: squared length of the edge opposite each corner."""
        return np.einsum("ijk,ijk->ij", self.edge_vectors, self.edge_vectors)

    @cached_property
    def mean_edge_length(self) -> float:
        # from the squares the overflow check needs anyway (a third of norm's passes)
        return float(np.sqrt(self.squared_edge_lengths).mean())

    @cached_property
    def local_coordinates(self) -> np.ndarray:
        """(m,3) complex128: each face laid flat isometrically, corner positions as x + iy.

        Corner 0 at the origin, corner 1 on the positive x axis, corner 2 above it, so the
        flat triangle is counter-clockwise (orientation preserved).
        """
        E = self.edge_vectors
        e01 = E[:, 2]
        e02 = -E[:, 1]
        l01 = np.linalg.norm(e01, axis=1)
        x = e01 / l01[:, None]
        x2 = np.einsum("ij,ij->i", e02, x)
        y2 = self.double_areas / l01
        W = np.zeros((self.m, 3), dtype=np.complex128)
        W[:, 1] = l01
        W[:, 2] = x2 + 1j * y2
        return W

    @cached_property
    def flat_edges(self) -> np.ndarray:
        """(m,3) complex128: edge opposite each corner in the flat frame, w_{k+2} - w_{k+1}."""
        W = self.local_coordinates
        return np.stack([W[:, 2] - W[:, 1], W[:, 0] - W[:, 2], W[:, 1] - W[:, 0]], axis=1)

    def complex_derivatives(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per face (dz/dw, dz/dw_bar) of the piecewise-linear map z (n,) complex.

        dz/dw = sum_k z_k (-i conj(E_k)) / 4A is the closest similarity (rotation-scale) of
        the face's Jacobian, dz/dw_bar = sum_k z_k i E_k / 4A its anti-conformal part; the
        face is flipped exactly when |dz/dw_bar| > |dz/dw| (paper ch. 1, 4.1, 6.1.1).
        """
        z = np.asarray(z, dtype=np.complex128)
        return self._derivative_operators[0] @ z, self._derivative_operators[1] @ z

    @cached_property
    def _derivative_operators(self):
        """Sparse (m,n) operators of dz/dw and dz/dw_bar: called every iteration by ARAP, its
        overlap prevention and the refinement, a product with 3 entries per row is ~10x
        faster than gathering z[F] each time."""
        import scipy.sparse as sp
        E = self.flat_edges
        four_a = 2 * self.double_areas[:, None]
        rows = np.repeat(np.arange(self.m), 3)
        cols = self.F.ravel()
        shape = (self.m, self.n)
        return (sp.csr_matrix(((-1j * np.conj(E) / four_a).ravel(), (rows, cols)), shape=shape),
                sp.csr_matrix(((1j * E / four_a).ravel(), (rows, cols)), shape=shape))

    @cached_property
    def cotangents(self) -> np.ndarray:
        """(m,3) float64: cotangent of the angle at each corner."""
        E = self.edge_vectors
        # angle at corner k lies between the edges towards corners k+1 and k+2, i.e.
        # -E[:, k+2] and E[:, k+1]; cot = dot / |cross| with |cross| = 2A.
        cots = np.empty((self.m, 3))
        for k in range(3):
            a = -E[:, (k + 2) % 3]
            b = E[:, (k + 1) % 3]
            cots[:, k] = np.einsum("ij,ij->i", a, b) / self.double_areas
        return cots

    @cached_property
    def angles(self) -> np.ndarray:
        """(m,3) float64: interior angle at each corner, radians."""
        return np.arctan2(1.0, self.cotangents) % np.pi

    # ------------------------------------------------------------------ operators
    @cached_property
    def laplacian(self):
        """(n,n) scipy.sparse.csc_matrix: positive semidefinite cotangent Laplacian.

        L_ij = -(cot a_ij + cot b_ij)/2, L_ii = -sum_j L_ij, so that u^T L u / 2 is the
        Dirichlet energy (1/2) int |grad u|^2 (paper ch. 1).
        """
        return self.edge_matrix(self.cotangent_edge_weights())

    def cotangent_edge_weights(self, face_weight=None, cotangents=None) -> np.ndarray:
        """(E,) float64: per undirected edge, sum over its faces of w_T cot(opposite angle)/2.

        face_weight : (m,) per-face factor w_T, default 1 (the cotangent Laplacian's weights).
        cotangents : (m,3) the angles' cotangents of another reference on the same faces
            (the deformation's UV triangles), default this mesh's own.
        """
        _, inverse, _ = self._undirected
        cot = self.cotangents if cotangents is None else cotangents
        cot = cot if face_weight is None else cot * face_weight[:, None]
        # halfedge block k is the edge opposite corner k
        return np.bincount(inverse, weights=0.5 * cot.T.ravel(), minlength=len(self.edges))

    def edge_matrix(self, w, fmt: str = "csc"):
        """(n,n) Hermitian Laplacian-structured matrix from per-edge weights w (E,), csc
        (or csr with ``fmt="csr"``).

        Entry (i,j) for edge i<j is -w, (j,i) is -conj(w), the diagonal holds the sums of
        Re(w) over incident edges. The 2E + n entries go straight into the cached pattern
        (`_edge_pattern`): no COO sort or duplicate sum per matrix.
        """
        if fmt not in ("csc", "csr"):
            raise ValueError(f"fmt must be 'csc' or 'csr', got {fmt!r}")
        edges = self.edges
        indptr, indices, slot = self._edge_pattern
        w = np.asarray(w)
        diag = np.bincount(edges.ravel(), weights=np.repeat(w.real, 2), minlength=self.n)
        data = np.empty(len(indices), dtype=np.result_type(w.dtype, np.float64))
        # the pattern is symmetric: row i of the csr holds column i of the csc, whose
        # entries are the transposed ones, -conj(w) above the diagonal and -w below
        upper, lower = (-w, -np.conj(w)) if fmt == "csr" else (-np.conj(w), -w)
        k = len(edges)
        # the three parts put in place one by one: no (2E + n) concatenation in between
        data[slot[:k]] = upper
        data[slot[k:2 * k]] = lower
        data[slot[2 * k:]] = diag
        # own index arrays: an in-place index operation on one matrix (eliminate_zeros)
        # must not change the pattern of the next
        return compressed_matrix(fmt, data, indices.copy(), indptr.copy(), (self.n, self.n))

    @cached_property
    def _edge_pattern(self):
        """(indptr, indices, slot) of the symmetric pattern of every edge matrix (the vertex
        graph plus the diagonal, columns sorted in each row) and the slot of each of its
        2E + n entries: (i,j) per edge i<j, then (j,i) per edge, then (v,v) per vertex."""
        E, n = self.edges, self.n          # sorted by (i, j), i < j
        itype = np.int32 if 2 * len(E) + n < 2 ** 31 else np.int64
        below = np.bincount(E[:, 1], minlength=n)      # entries left of row v's diagonal
        above = np.bincount(E[:, 0], minlength=n)
        indptr = np.zeros(n + 1, dtype=np.int64)
        np.cumsum(below + 1 + above, out=indptr[1:])
        diag = indptr[:-1] + below
        k = np.arange(len(E))
        first = np.searchsorted(E[:, 0], np.arange(n + 1))   # the upper triangle's indptr
        # (i, j), i < j: right of row i's diagonal, in edge order (sorted by j within i)
        up = diag[E[:, 0]] + 1 + k - first[E[:, 0]]
        # (j, i): left of row j's diagonal, sorted by i within j: the transpose of the
        # upper triangle, the edges in the stable order of j; by scipy's counting sort
        # (half the time of a stable argsort on large meshes), by the argsort below
        # TRANSPOSE_SORT_BELOW edges (the transpose's fixed cost is 50 us: the same order)
        if len(E) < TRANSPOSE_SORT_BELOW:
            order = np.argsort(E[:, 1], kind="stable")
            tptr = np.zeros(n + 1, dtype=np.int64)
            np.cumsum(below, out=tptr[1:])
        else:
            T = compressed_matrix("csr", k, E[:, 1], first, (n, n)).tocsc()
            order, tptr = T.data, T.indptr
        head = np.repeat(np.arange(n), np.diff(tptr))
        low = np.empty(len(E), dtype=np.int64)
        low[order] = indptr[head] + np.arange(len(E)) - tptr[head]
        slot = np.concatenate([up, low, diag])
        indices = np.empty(len(slot), dtype=itype)
        indices[slot] = np.concatenate([E[:, 1], E[:, 0], np.arange(n)])
        return indptr.astype(itype), indices, slot

    @cached_property
    def mass(self) -> np.ndarray:
        """(n,) float64 lumped (barycentric) vertex areas."""
        return np.bincount(self.F.ravel(), weights=np.repeat(self.areas / 3.0, 3), minlength=self.n)

    @cached_property
    def gradient(self):
        """(3m,n) scipy.sparse.csr_matrix: per-face gradient of a piecewise-linear function.

        grad phi_k = (N x e_k) / (2A) with e_k the edge opposite corner k (paper ch. 1);
        rows 3f..3f+2 hold the x, y, z components for face f. L = G^T diag(A) G.
        """
        N = self.face_normals_scaled / self.double_areas[:, None]
        E = self.edge_vectors
        g = np.cross(N[:, None, :], E) / self.double_areas[:, None, None]  # (m,3 corners,3 xyz)
        # Built as CSR directly: row 3f+c (component c of face f) holds the three corners of
        # f, so the row pointer is 0, 3, 6, ... and no COO sort or duplicate sum is needed;
        # corner columns are sorted within each row as CSR's canonical form asks.
        order = np.argsort(self.F, axis=1, kind="stable")                 # (m,3)
        cols = np.take_along_axis(self.F, order, axis=1).astype(np.int32)
        data = np.take_along_axis(g, order[:, :, None], axis=1)           # (m,3 sorted,3 xyz)
        data = np.ascontiguousarray(data.transpose(0, 2, 1)).ravel()     # rows (f, c), cols
        indices = np.repeat(cols[:, None, :], 3, axis=1).ravel()
        indptr = np.arange(0, 9 * self.m + 1, 3, dtype=np.int32 if 9 * self.m < 2 ** 31
                           else np.int64)
        G = compressed_matrix("csr", data, indices, indptr, (3 * self.m, self.n))
        return G

    # ------------------------------------------------------------------ topology
    @cached_property
    def edge_graph(self):
        """(n,n) scipy.sparse.csr_matrix: upper triangle of the edge graph, entry (i,j),
        i<j, the 3D length of edge ij (shortest paths: `geodesic.edge_path_distance`)."""
        E = self.edges      # sorted by (i, j): the CSR arrays directly
        length = self._edge_lengths()
        # row pointer by counting (a binary search per row read the strided column)
        indptr = np.zeros(self.n + 1, dtype=np.int64)
        np.cumsum(np.bincount(E[:, 0], minlength=self.n), out=indptr[1:])
        return compressed_matrix("csr", length, E[:, 1], indptr, (self.n, self.n))

    @cached_property
    def edge_graph_symmetric(self):
        """(n,n) scipy.sparse.csr_matrix: the edge graph in both directions, entries (i,j)
        and (j,i) the 3D length of edge ij, no diagonal. Shortest paths on it run as a
        directed graph: scipy's undirected sweep transposes the upper triangle on every call
        (a third of its time on a small mesh). Written into the edge-matrix pattern
        (`_edge_pattern`, which the energies build anyway) with its diagonal cut out."""
        indptr, indices, slot = self._edge_pattern
        n, ne = self.n, len(self.edges)
        length = self.edge_graph.data if "edge_graph" in self.__dict__ else \
            self._edge_lengths()
        data = np.empty(len(indices))
        data[slot[:ne]] = length
        data[slot[ne:2 * ne]] = length
        off = np.ones(len(indices), dtype=bool)
        off[slot[2 * ne:]] = False
        # one diagonal entry per row: row i starts i entries earlier without them
        G = compressed_matrix("csr", data[off], indices[off],
                              indptr - np.arange(n + 1, dtype=indptr.dtype), (n, n))
        return G

    def _edge_lengths(self) -> np.ndarray:
        """(E,) float64 3D length of every edge (`edges` order)."""
        Et = np.ascontiguousarray(self.edges.T)
        return row_norms(self.V.take(Et[1], axis=0) - self.V.take(Et[0], axis=0))

    @cached_property
    def halfedges(self) -> np.ndarray:
        """(3m,2) int64 directed edges (tail, head) in face orientation, corner order."""
        F = self.F
        return np.concatenate([F[:, [1, 2]], F[:, [2, 0]], F[:, [0, 1]]])

    @cached_property
    def _undirected(self):
        """(unique sorted edges, halfedge -> edge index, faces per edge), via int64 keys
        (a 1-D unique is an order of magnitude faster than ``np.unique(axis=0)``)."""
        H = self.halfedges
        n = self.n
        key = np.minimum(H[:, 0], H[:, 1]) * n + np.maximum(H[:, 0], H[:, 1])
        # np.unique(key, return_inverse=True, return_counts=True) written out, without its
        # second gather and flag copies; below 2^16 vertices sorted by `_key_order`'s radix
        # passes (half the stable sort's time on a 10k-vertex island). The arrays do not
        # depend on the order of equal keys (`_undirected_of_sorted`)
        order = _key_order(key, n) if n < 2 ** 16 else np.argsort(key, kind="stable")
        ordered = key[order]
        if len(key) == 0:
            return np.zeros((0, 2), dtype=np.int64), np.zeros(0, dtype=np.intp), \
                np.zeros(0, dtype=np.int64)
        return _undirected_of_sorted(n, order, ordered, ordered[1:] == ordered[:-1])

    @cached_property
    def edges(self) -> np.ndarray:
        """(E,2) int64 unique undirected edges, sorted."""
        return self._undirected[0]

    @cached_property
    def boundary_halfedges(self) -> np.ndarray:
        """(k,2) int64 directed boundary edges (tail, head) in face orientation."""
        uniq, inverse, counts = self._undirected
        return self.halfedges[counts[inverse] == 1]

    @cached_property
    def boundary_loops(self) -> list[np.ndarray]:
        """Ordered vertex loops of the boundary, longest first (ties: smallest vertex first).

        Each loop follows the face orientation (the surface lies to its left).
        """
        B = self.boundary_halfedges
        if len(B) == 0:
            return []
        # a vertex where pieces of the surface meet only at the vertex has two boundary
        # edges leaving it: no single next boundary vertex, so no simple loop through it
        _check_bowtie(np.bincount(B[:, 0], minlength=self.n),
                      np.bincount(B[:, 1], minlength=self.n))
        # the walk on Python ints (a dict of successors, a set of visited vertices): numpy
        # scalar indexing costs a microsecond a step, most of the walk on a small island
        tails = B[:, 0].tolist()
        nxt = dict(zip(tails, B[:, 1].tolist()))
        seen: set = set()
        loops = []
        for start in sorted(tails):
            if start in seen:
                continue
            loop = [start]
            seen.add(start)
            v = nxt[start]
            while v != start:
                if v < 0 or v in seen:      # no boundary edge leaves the last vertex
                    _raise_bowtie(loop[-1] if v < 0 else v)
                seen.add(v)
                loop.append(v)
                v = nxt.get(v, -1)
            loops.append(np.array(loop, dtype=np.int64))
        loops.sort(key=lambda l: (-len(l), int(l.min())))
        return loops

    @cached_property
    def boundary_vertices(self) -> np.ndarray:
        """(k,) int64 sorted vertices on the boundary."""
        return np.unique(self.boundary_halfedges[:, 0])

    @cached_property
    def outer_loop(self) -> int:
        """Index in `boundary_loops` of the outer boundary: the longest loop in 3D."""
        loops = self.boundary_loops
        if len(loops) == 1:
            return 0
        # row_norms is np.linalg.norm(axis=1) bit for bit; l[1:] + l[:1] is np.roll(l, -1)
        lengths = [row_norms(self.V.take(l, axis=0)
                             - self.V.take(np.concatenate([l[1:], l[:1]]), axis=0)).sum()
                   for l in loops]
        return int(np.argmax(lengths))

    def filled_holes(self) -> tuple[np.ndarray, np.ndarray]:
        """The mesh with every inner boundary loop closed by a fan around its centroid.

        Returns V (n+h,3), F (m+k,3): the first n vertices and m faces are the original ones.
        Free-boundary conformal maps of multiply connected islands shrink the holes to points
        and overlap (measured on halftunnel); filling them, as Blender's unwrap does by
        default, keeps the holes open and makes the map far more conformal.
        """
        loops = [l for k, l in enumerate(self.boundary_loops) if k != self.outer_loop]
        if not loops:
            return self.V, self.F
        V, F = [self.V], [self.F]
        for k, loop in enumerate(loops):
            c = self.n + k
            V.append(self.V[loop].mean(axis=0)[None])
            # the loop runs with the surface on its left; the hole lies on its right, so the
            # fan triangles traverse each loop edge backwards
            fan = np.empty((len(loop), 3), dtype=np.int64)
            fan[:-1, 0], fan[-1, 0] = loop[1:], loop[0]       # np.roll(loop, -1)
            fan[:, 1], fan[:, 2] = loop, c
            F.append(fan)
        return np.vstack(V), np.vstack(F)

    def filled_geometry(self) -> "MeshGeometry":
        """MeshGeometry of `filled_holes()` whose per-face quantities already computed here
        (edge vectors, areas, cotangents) are this mesh's
        followed by the fans' alone, and whose boundary vertices are the outer loop's: the
        same numbers as computed anew (each is computed face by face), without a second pass
        over the real faces. Self when there are no inner loops."""
        V, F = self.filled_holes()
        if len(F) == self.m:
            return self
        filled = MeshGeometry(V, F)
        fans = MeshGeometry.__new__(MeshGeometry)
        fans.V, fans.F = filled.V, filled.F[self.m:]
        fans.n, fans.m, fans._factors = filled.n, len(fans.F), {}
        # what the energies and pins read on the filled mesh (the rest follows from
        # edge_vectors when asked for)
        for name in ("edge_vectors", "double_areas", "areas", "cotangents"):
            if name in self.__dict__:
                filled.__dict__[name] = np.concatenate([self.__dict__[name],
                                                        getattr(fans, name)])
        filled.__dict__["boundary_vertices"] = np.sort(self.boundary_loops[self.outer_loop])
        if "_undirected" in self.__dict__:
            filled.__dict__["_undirected"] = self._filled_undirected(fans.F)
        return filled

    def _filled_undirected(self, fans: np.ndarray):
        """`_undirected` of the hole-filled mesh from this mesh's, without a sort.

        fans : (k,3) int64 the fan faces (next, v, c) of `filled_holes`, one per inner-loop
        vertex v. The filled mesh's edges are these edges and one spoke (v, c) per fan;
        in (min, max) order a spoke comes right after the edges leaving v (c exceeds every
        real vertex), so every edge moves by the spokes of smaller vertices. Its halfedge
        blocks are this mesh's with the fans' appended: (v, c) and (c, next) are spokes,
        (next, v) the boundary edge leaving v, now shared by two faces. The same arrays as
        `np.unique` of the filled mesh's keys."""
        E, inverse, counts = self._undirected
        order = np.argsort(fans[:, 1])
        spoke_v = fans[order, 1]                           # sorted, each vertex once
        spoke_at = np.searchsorted(E[:, 0], spoke_v, side="right") + np.arange(len(fans))
        edge_at = np.arange(len(E)) + np.searchsorted(spoke_v, E[:, 0], side="left")
        uniq = np.empty((len(E) + len(fans), 2), dtype=E.dtype)
        uniq[edge_at] = E
        uniq[spoke_at, 0], uniq[spoke_at, 1] = spoke_v, fans[order, 2]
        spoke_of = np.zeros(self.n, dtype=np.intp)
        spoke_of[spoke_v] = spoke_at
        H = self.halfedges
        boundary = counts[inverse] == 1
        leaving = np.zeros(self.n, dtype=np.intp)         # the boundary edge leaving v
        leaving[H[boundary, 0]] = inverse[boundary]
        closed = edge_at[leaving[fans[:, 1]]]
        moved, m = edge_at[inverse], self.m
        inv = np.concatenate([moved[:m], spoke_of[fans[:, 1]], moved[m:2 * m],
                              spoke_of[fans[:, 0]], moved[2 * m:], closed])
        cnt = np.empty(len(uniq), dtype=counts.dtype)
        cnt[edge_at] = counts
        cnt[closed] += 1
        cnt[spoke_at] = 2
        return uniq, inv, cnt

    # ------------------------------------------------------------------ checks
    def check_disc_like(self) -> None:
        """Raise MeshError unless the mesh is one connected, manifold, oriented piece with a
        boundary, no loose vertices and no zero-area faces (what every unwrap needs)."""
        from scipy.sparse.csgraph import connected_components
        _, inverse, counts = self._undirected
        if (counts > 2).any():
            raise MeshError(f"island has {int((counts > 2).sum())} non-manifold edges "
                            "(shared by more than two faces)")
        # Orientation: an interior edge must be used once in each direction, its two
        # halfedges' forward flags summing to 1 (summed over every edge, read on the
        # interior ones: no masked gathers)
        H = self.halfedges
        per_edge = np.bincount(inverse, weights=H[:, 0] < H[:, 1], minlength=len(counts))
        bad = np.flatnonzero((counts == 2) & (per_edge != 1))
        if len(bad):
            self._raise_orientation(int(bad[0]), len(bad))
        used = np.zeros(self.n, dtype=bool)
        used[self.F.ravel()] = True
        if not used.all():
            raise MeshError(f"island has {int((~used).sum())} vertices not used by any face")
        self._check_finite_geometry()
        tiny = self.double_areas <= 1e-14 * max(self.mean_edge_length, 1e-300) ** 2
        if tiny.any():
            raise MeshError(f"island has {int(tiny.sum())} zero-area faces (first: face "
                            f"{int(np.flatnonzero(tiny)[0])}): dissolve degenerate geometry "
                            "first")
        ncomp, _ = connected_components(*self._component_graph())
        if ncomp != 1:
            raise MeshError(f"island is not connected ({ncomp} pieces)")
        if len(self.boundary_halfedges) == 0:
            raise MeshError("island is closed (0 boundary loops): mark seams")
        loops = self.boundary_loops  # raises for non-manifold (bow-tie) boundary vertices
        # Euler: V - E + F = 2 - 2g - b. A handle cannot be flattened without overlap.
        genus = (2 - len(loops) - (self.n - len(self.edges) + self.m)) // 2
        if genus > 0:
            raise MeshError(f"island has {genus} handle(s) (genus {genus}): "
                            "mark seams that cut through each handle")

    def _component_graph(self) -> tuple:
        """(graph, directed, connection) arguments of `connected_components` giving the
        island's pieces. With one boundary loop the pins' shortest paths run on this mesh's
        symmetric edge graph (no holes to fill), and its strong components are the pieces
        without the transpose an undirected count makes (a third of the time); otherwise
        the upper triangle (`edge_graph`, CSR without a sort), undirected. Bow-tie vertices
        are reported later, in the checks' order: here they only choose the upper one."""
        try:
            one_loop = len(self.boundary_loops) == 1
        except MeshError:
            one_loop = False
        if one_loop:
            return self.edge_graph_symmetric, True, "strong"
        return self.edge_graph, False, "weak"

    def _check_finite_geometry(self) -> None:
        """Raise when a face's edge lengths or area overflow float64 (finite coordinates
        beyond ~1e154, whose squares are infinite): the matrices built from them would hold
        NaN. `solve.solve_island` rescales such islands first; direct calls land here."""
        with np.errstate(over="ignore", invalid="ignore"):     # the overflow is the finding
            # a length overflows exactly when its squared sum does: no square roots needed
            squares = self.squared_edge_lengths
            bad = ~(np.isfinite(self.double_areas) & np.isfinite(squares).all(axis=1))
        if bad.any():
            f = int(np.flatnonzero(bad)[0])
            raise MeshError(f"face {f} (vertices {', '.join(map(str, self.F[f]))}) is too large "
                            f"for float64: its area overflows (coordinates up to "
                            f"{float(np.abs(self.V).max()):.3g}, {int(bad.sum())} such faces); "
                            "scale the mesh down, or unwrap it with solve_island, which "
                            "rescales the island")

    def _raise_orientation(self, e: int, count: int) -> None:
        """MeshError naming the two faces across edge `e` (both run it the same way) and the
        edge's vertices; `count` such edges in all."""
        faces = np.flatnonzero(self._undirected[1] == e) % self.m   # halfedge block = corner
        i, j = map(int, self.edges[e])
        more = f" ({count} such edges)" if count > 1 else ""
        raise MeshError(f"faces {int(faces[0])} and {int(faces[1])} have opposite orientation "
                        f"across the edge between vertices {i} and {j}{more}: recalculate "
                        "normals (make them consistent)")

    # ------------------------------------------------------------------ factor cache
    def factor(self, key, build):
        """Return the cached factorization `key`, creating it with `build()` on first use.

        Solvers that share a matrix (the Laplacian for geodesics and ARAP, say) reuse one
        factorization through this cache.
        """
        if key not in self._factors:
            self._factors[key] = build()
        return self._factors[key]


_any, _all, _max = np.logical_or.reduce, np.logical_and.reduce, np.maximum.reduce

# Coordinates below which no per-face product of `one_loop_disc` can overflow: edges below
# 2e75, the cross product's components below 1e151, their squares' sum below 1e303.
ONE_LOOP_MAX_COORDINATE = 1e75


class OneLoopDisc:
    """What `one_loop_disc` computed on an island that passed its checks: `MeshGeometry`'s
    quantities per halfedge, the same numbers by the same operations.

    n, m : vertices, faces; corners : (6m,) int64 F's columns 0, 1, 2, 0, 1, 2; tail, head :
    (3m,) int64 views of it, the halfedges (`MeshGeometry.halfedges` as columns: block k,
    rows k m .. (k+1) m - 1, is the edge opposite corner k);
    forward, backward : (3m,) int64 the keys tail n + head and head n + tail; boundary_mask :
    (3m,) bool the halfedges without a twin; twin : (3m,) int64 the halfedge running the
    other way (itself on the boundary); tails : (3m,3) float64 the tails' positions;
    vectors : (3m,3) head minus tail (`edge_vectors` block by block); lengths : (3m,);
    double_areas : (m,); cotangents : (3m,) of the corner opposite each halfedge
    (`cotangents.T.ravel()`); keys : (2E,) sorted int64, every directed vertex pair i n + j
    of an edge once (graph_order: the argsort that made it of the halfedges' keys followed by
    the boundary halfedges' reversed ones), and indptr : (n+1,) its rows (the symmetric
    edge graph's csr), graph_lengths : (2E,) the edges' lengths in that order;
    boundary : (k,) int64 the sorted boundary vertices (`boundary_vertices`); vertices :
    (n,3) the positions, set only on a hole-filled island (`lscm._filled_disc`).
    """

    __slots__ = ("n", "m", "vertices", "corners", "tail", "head", "forward", "backward",
                 "boundary_mask", "twin", "tails", "vectors", "lengths", "double_areas",
                 "cotangents", "keys", "indptr", "graph_order", "graph_lengths", "boundary")


def one_loop_disc(V: np.ndarray, F: np.ndarray, geom=None) -> OneLoopDisc | None:
    """The checks of `MeshGeometry.check_disc_like` for an island with one boundary loop in
    one pass, the arrays they compute kept for the solve (a small island's set-up is
    numpy's and Python's per-call costs, not arithmetic, so every array is made once, per
    halfedge, and the edge list is never formed).

    V (n,3) float64 and F (m,3) int64 as `as_mesh` returns them. Returns None when any
    check fails, the island has no boundary or more than one loop, or its coordinates
    reach ONE_LOOP_MAX_COORDINATE: the caller then takes `MeshGeometry`'s path, whose
    checks name the fault, and which fills holes. Connectivity is not checked here: with
    one loop a vertex is in another piece exactly when the pins' shortest-path sweep from
    the boundary does not reach it (`MeshGeometry._component_graph` counts the strong
    components of the same graph). geom : the `MeshGeometry` of (V, F) or None; an island
    that is manifold and oriented but has another boundary than one loop (holes, which the
    general path fills) leaves its edges there (`_undirected`, from the sort made here).
    """
    n, m = len(V), len(F)
    # reductions and sorts are called as ufunc reductions and methods throughout: numpy's
    # Python wrappers (np.any, np.argsort, np.flatnonzero, ...) are a third of a small
    # island's set-up
    if not _max(np.abs(V), axis=None) < ONE_LOOP_MAX_COORDINATE:
        return None
    # corners 0, 1, 2, 0, 1, 2 of every face, block by block: the tails are blocks 1-3,
    # the heads blocks 2-4 (views, one copy)
    Ft = F.T.ravel()
    corners = np.concatenate([Ft, Ft])
    tail, head = corners[m:4 * m], corners[2 * m:5 * m]
    forward = tail * n + head
    backward = head * n + tail
    # the halfedges of one edge next to each other (`_undirected`'s keys, min n + max; which
    # of a pair comes first does not matter here)
    along = forward < backward              # tail < head
    key = np.minimum(forward, backward)
    order = _key_order(key, n)
    ordered = key[order]
    pair = ordered[1:] == ordered[:-1]
    if _any(pair[1:] & pair[:-1]):
        return None                     # an edge of more than two faces
    runs = along[order]
    if _any(pair & (runs[1:] == runs[:-1])):
        return None                     # two faces of opposite orientation across it
    k = pair.nonzero()[0]
    nb = 3 * m - 2 * len(k)             # boundary halfedges
    # V - E + F = 2 - 2g - 1 with E = (3m + nb) / 2: no handle, and a boundary
    if nb == 0 or 2 * (n + m) - 3 * m - nb != 2:
        if geom is not None and "_undirected" not in geom.__dict__:
            geom.__dict__["_undirected"] = _undirected_of_sorted(n, order, ordered, pair)
        return None
    first, second = order[k], order[k + 1]
    twin = np.arange(3 * m)                # a boundary halfedge: itself
    twin[first], twin[second] = second, first
    boundary = np.empty(3 * m, dtype=bool)
    boundary.fill(True)
    boundary[first] = boundary[second] = False
    d = OneLoopDisc()
    d.corners = corners
    d.n, d.m, d.tail, d.head = n, m, tail, head
    d.forward, d.backward, d.boundary_mask = forward, backward, boundary
    d.twin = twin
    if not (_one_loop_walk(d) and _one_loop_faces(d, V) and _one_loop_graph(d)):
        return None
    return d


# Keys above which `_key_order` sorts by two radix passes: numpy's quicksort of int64 slows
# down sharply past a few thousand entries on this machine (CPU us, quicksort / radix: 30 /
# 47 at 2949 keys, 205 / 98 at 5982).
RADIX_SORT_ABOVE = 4096


def _key_order(keys: np.ndarray, n: int) -> np.ndarray:
    """A permutation sorting vertex-pair keys i n + j (int64, 0 <= i, j < n); equal keys in
    any order. Many keys of a graph below 2^16 vertices: numpy's stable sort of uint16 (a
    radix sort) by j, then by i."""
    if len(keys) <= RADIX_SORT_ABOVE or n >= 2 ** 16:
        return keys.argsort()
    i = keys // n
    order = (keys - i * n).astype(np.uint16).argsort(kind="stable")
    return order[i.astype(np.uint16).take(order).argsort(kind="stable")]


def _undirected_of_sorted(n: int, order, ordered, pair):
    """`MeshGeometry._undirected` (edges, halfedge -> edge, faces per edge) from the
    halfedges' keys min n + max sorted (ordered = keys[order]; pair: ordered[1:] ==
    ordered[:-1]): the same arrays, whatever order the sort left equal keys in."""
    first = np.empty(len(ordered), dtype=bool)
    first[0] = True
    np.logical_not(pair, out=first[1:])
    ukey = ordered[first]
    inverse = np.empty(len(ordered), dtype=np.intp)
    inverse[order] = np.cumsum(first) - 1
    counts = np.diff(np.append(np.flatnonzero(first), len(ordered)))
    return np.column_stack([ukey // n, ukey % n]), inverse, counts


def _one_loop_walk(d: OneLoopDisc) -> bool:
    """True when the boundary halfedges of `one_loop_disc` d form one simple loop
    (`boundary_loops`' walk: no bow-tie vertex, no second loop); sets d.boundary."""
    tails = d.tail[d.boundary_mask].tolist()
    nb = len(tails)
    nxt = dict(zip(tails, d.head[d.boundary_mask].tolist()))
    if len(nxt) != nb:                  # two boundary edges leave a vertex
        return False
    start = min(tails)
    v = nxt[start]
    for _ in range(nb - 1):
        if v == start:                  # back before every boundary edge: two loops
            return False
        v = nxt.get(v, -1)              # -1: no boundary edge leaves v (a bow-tie)
    if v != start:
        return False
    d.boundary = np.array(tails, dtype=np.int64)
    d.boundary.sort()
    return True


def _one_loop_faces(d: OneLoopDisc, V: np.ndarray) -> bool:
    """Per-halfedge and per-face arrays of `one_loop_disc` (`MeshGeometry.edge_vectors`,
    `face_normals_scaled`, `double_areas`, `cotangents`, `_edge_lengths` of the same
    operands in the same operations); False for a zero-area face (`check_disc_like`'s
    threshold, on the mean of the same lengths)."""
    m = d.m
    P = V.take(d.corners[m:5 * m], axis=0)        # blocks: corners 1, 2, 0, 1
    d.tails = P[:3 * m]
    E = d.vectors = P[m:] - d.tails
    # np.cross(a, b) of a = E[2m:], b = -e, e = E[m:2m]: its components k, a[k+1] b[k+2] -
    # a[k+2] b[k+1], are a[k+2] e[k+1] - a[k+1] e[k+2] exactly (negation is exact, rounding
    # symmetric), column by column (strided views: no copies); their norm as `row_norms`
    a0, a1, a2 = E[2 * m:, 0], E[2 * m:, 1], E[2 * m:, 2]
    e0, e1, e2 = E[m:2 * m, 0], E[m:2 * m, 1], E[m:2 * m, 2]
    c0, c1, c2 = a2 * e1 - a1 * e2, a0 * e2 - a2 * e0, a1 * e0 - a0 * e1
    double = d.double_areas = np.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
    length = d.lengths = row_norms(E)
    if np.minimum.reduce(double) <= \
            1e-14 * max(float(np.add.reduce(length)) / len(length), 1e-300) ** 2:
        return False
    # the angle at corner k lies between -E[k+2] and E[k+1]: cot = dot / (2A), the sum of
    # the negated products the negated sum
    E2 = np.concatenate((E, E))
    dots = np.einsum("ij,ij->i", E2[2 * m:5 * m], E2[m:4 * m])
    d.cotangents = (dots.reshape(3, m) / -double).ravel()
    return True


def _one_loop_graph(d: OneLoopDisc) -> bool:
    """The symmetric edge graph of `one_loop_disc` d as sorted vertex-pair keys, their rows
    and lengths (`edge_graph_symmetric`'s csr); False when a vertex has no edge (a loose
    vertex: `check_disc_like`'s "not used by any face")."""
    n = d.n
    b = d.boundary_mask
    # (i, j) of every halfedge and (j, i) of the boundary ones: each pair once
    keys = np.concatenate([d.forward, d.backward[b]])
    order = d.graph_order = _key_order(keys, n)
    d.keys = keys[order]
    d.graph_lengths = np.concatenate([d.lengths, d.lengths[b]])[order]
    d.indptr = d.keys.searchsorted(np.arange(0, n * n + 1, n))
    return bool(_all(d.indptr[1:] > d.indptr[:-1]))
