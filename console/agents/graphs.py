"""Communication graphs for the opinion network: builders, a CLI spec parser, spectra helpers.

Every builder returns a symmetric scipy CSR adjacency with 0/1 entries and no self loops
(``from_csv`` keeps weights if the file has them). Random builders take one explicit,
seeded :class:`numpy.random.Generator`.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

_MAX_CONNECT_TRIES = 200


def _check_n(n: int, name: str = "n", minimum: int = 1) -> int:
    if isinstance(n, bool) or int(n) != n or n < minimum:
        raise ValueError(f"{name} must be an integer ≥ {minimum}, got {n}")
    return int(n)


def _from_edges(n: int, rows: np.ndarray, cols: np.ndarray) -> sp.csr_matrix:
    """Symmetric 0/1 CSR from an undirected edge list (duplicates and loops dropped)."""
    rows = np.asarray(rows, dtype=np.int64)
    cols = np.asarray(cols, dtype=np.int64)
    keep = rows != cols
    r = np.concatenate([rows[keep], cols[keep]])
    c = np.concatenate([cols[keep], rows[keep]])
    A = sp.csr_matrix((np.ones(r.size), (r, c)), shape=(n, n))
    A.sum_duplicates()
    A.data[:] = 1.0  # duplicates summed to 2: back to 0/1
    A.sort_indices()
    return A


def ring(n: int) -> sp.csr_matrix:
    """The cycle graph C_n (n ≥ 3): agent i talks to i ± 1 mod n."""
    n = _check_n(n, minimum=3)
    i = np.arange(n)
    return _from_edges(n, i, (i + 1) % n)


def path(n: int) -> sp.csr_matrix:
    """The path graph P_n (n ≥ 2): agent i talks to i ± 1."""
    n = _check_n(n, minimum=2)
    i = np.arange(n - 1)
    return _from_edges(n, i, i + 1)


def complete(n: int) -> sp.csr_matrix:
    """The complete graph K_n (n ≥ 2)."""
    n = _check_n(n, minimum=2)
    r, c = np.triu_indices(n, k=1)
    return _from_edges(n, r, c)


def star(n: int) -> sp.csr_matrix:
    """The star graph on n ≥ 2 nodes, hub at index 0."""
    n = _check_n(n, minimum=2)
    leaves = np.arange(1, n)
    return _from_edges(n, np.zeros_like(leaves), leaves)


def erdos_renyi(n: int, p: float, rng: np.random.Generator) -> sp.csr_matrix:
    """A connected G(n, p) graph: sampled again until connected.

    Draws all n(n − 1)/2 candidate edges, so it is meant for small and medium graphs
    (a few thousand nodes); use :func:`random_geometric` for fleet-scale ones.

    Raises:
        ValueError: if no connected sample turns up in a bounded number of tries (p too
            small for n), or n / p are out of range.
    """
    n = _check_n(n, minimum=2)
    if not np.isfinite(p) or not 0 < p <= 1:
        raise ValueError(f"edge probability p must be in (0, 1], got {p}")
    r, c = np.triu_indices(n, k=1)
    for _ in range(_MAX_CONNECT_TRIES):
        keep = rng.random(r.size) < p
        A = _from_edges(n, r[keep], c[keep])
        if is_connected(A):
            return A
    raise ValueError(
        f"no connected G(n={n}, p={p}) graph in {_MAX_CONNECT_TRIES} tries; raise p "
        f"(connectivity needs p ≳ ln(n)/n = {math.log(n) / n:.3g})"
    )


def _geometric_radius(n: int, mean_degree: float) -> float:
    """Radius r giving the wanted mean degree in the unit square, edge effects included.

    For points uniform in [0, 1]², the expected number of others within r of one is
    (n − 1)(π r² − 8 r³/3 + r⁴/2) for r ≤ 1; solved by bisection.
    """
    target = mean_degree / (n - 1)

    def area(r: float) -> float:
        return math.pi * r * r - 8.0 * r**3 / 3.0 + r**4 / 2.0

    if target >= area(1.0):
        return math.sqrt(2.0)  # everything within reach: complete graph
    lo, hi = 0.0, 1.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if area(mid) < target else (lo, mid)
    return 0.5 * (lo + hi)


def random_geometric(
    n: int, mean_degree: float, rng: np.random.Generator, *, return_points: bool = False
) -> sp.csr_matrix | tuple[sp.csr_matrix, np.ndarray]:
    """A random geometric graph: n points uniform in the unit square, linked within r.

    The radius is chosen so that the expected mean degree is ``mean_degree`` (boundary
    effects included). The graph is not forced to be connected; check with
    :func:`is_connected` where the analysis needs it.

    Args:
        n: number of nodes.
        mean_degree: wanted mean degree (> 0, < n − 1).
        rng: the seeded generator for the points.
        return_points: also return the (n, 2) points (unit square, dimensionless).
    """
    n = _check_n(n, minimum=2)
    if not np.isfinite(mean_degree) or mean_degree <= 0:
        raise ValueError(f"mean_degree must be finite and > 0, got {mean_degree}")
    pts = rng.random((n, 2))
    r = _geometric_radius(n, float(mean_degree))
    pairs = cKDTree(pts).query_pairs(r, output_type="ndarray")
    A = _from_edges(n, pairs[:, 0], pairs[:, 1])
    return (A, pts) if return_points else A


def from_csv(path_: str | Path) -> sp.csr_matrix:
    """Read a square adjacency matrix (0/1 or weighted) from a comma-separated file.

    The diagonal is dropped (self coupling is α/β in the model). The matrix must be
    square, finite, non-negative and symmetric (undirected graph, Assumption 1).
    """
    p = Path(path_)
    if not p.is_file():
        raise ValueError(f"graph file {str(p)!r} does not exist")
    try:
        M = np.loadtxt(p, delimiter=",", dtype=float, ndmin=2)
    except ValueError as exc:
        raise ValueError(f"graph file {str(p)!r} is not a numeric CSV matrix: {exc}") from None
    if M.shape[0] != M.shape[1]:
        raise ValueError(f"graph file {str(p)!r} holds a {M.shape[0]}×{M.shape[1]} matrix; "
                         "an adjacency matrix must be square")
    if M.shape[0] < 2:
        raise ValueError(f"graph file {str(p)!r} needs at least 2 nodes")
    if not np.all(np.isfinite(M)):
        raise ValueError(f"graph file {str(p)!r} has NaN or infinite entries")
    if np.any(M < 0):
        raise ValueError(f"graph file {str(p)!r} has negative weights")
    if not np.allclose(M, M.T):
        raise ValueError(f"graph file {str(p)!r} is not symmetric (the graph must be undirected)")
    np.fill_diagonal(M, 0.0)
    A = sp.csr_matrix(M)
    A.eliminate_zeros()
    return A


_SPEC_HELP = ("ring:N, path:N, complete:N, star:N, random:N:P[:SEED], "
              "geometric:N:DEGREE[:SEED], or a path to a .csv file")


def parse_graph_spec(spec: str, rng: np.random.Generator | None = None) -> sp.csr_matrix:
    """Build a graph from a CLI string.

    Forms: ``ring:8``, ``path:5``, ``complete:5``, ``star:6``, ``random:50:0.2:SEED``
    (connected Erdős–Rényi), ``geometric:N:DEG:SEED`` (random geometric, mean degree DEG),
    or a path to a CSV adjacency file. A SEED in the spec wins over ``rng``; with neither,
    seed 0 is used so that the same spec always gives the same graph.
    """
    spec = spec.strip()
    if spec.lower().endswith(".csv"):
        return from_csv(spec)
    kind, *fields = spec.split(":")
    kind = kind.lower()

    def num(i: int, cast: type, what: str) -> float | int:
        try:
            text = fields[i]
            v = cast(text)
        except (IndexError, ValueError):
            raise ValueError(f"graph spec {spec!r}: bad or missing {what}; use {_SPEC_HELP}"
                             ) from None
        if cast is float and not math.isfinite(v):
            raise ValueError(f"graph spec {spec!r}: {what} must be finite")
        return v

    def generator(i: int) -> np.random.Generator:
        if len(fields) > i:
            return np.random.default_rng(int(num(i, int, "seed")))
        return rng if rng is not None else np.random.default_rng(0)

    simple = {"ring": ring, "path": path, "complete": complete, "star": star}
    if kind in simple:
        if len(fields) != 1:
            raise ValueError(f"graph spec {spec!r}: {kind} takes one field, N")
        return simple[kind](num(0, int, "node count N"))
    if kind in ("random", "erdos_renyi"):
        if len(fields) not in (2, 3):
            raise ValueError(f"graph spec {spec!r}: use random:N:P[:SEED]")
        return erdos_renyi(num(0, int, "node count N"), num(1, float, "edge probability P"),
                           generator(2))
    if kind == "geometric":
        if len(fields) not in (2, 3):
            raise ValueError(f"graph spec {spec!r}: use geometric:N:DEGREE[:SEED]")
        return random_geometric(num(0, int, "node count N"), num(1, float, "mean degree"),
                                generator(2))
    raise ValueError(f"unknown graph spec {spec!r}; use {_SPEC_HELP}")


def is_connected(adjacency: sp.spmatrix | np.ndarray) -> bool:
    """True when the undirected graph has a single connected component."""
    A = sp.csr_matrix(adjacency)
    if A.shape[0] <= 1:
        return True
    n_comp, _ = connected_components(A, directed=False)
    return n_comp == 1


def degrees(adjacency: sp.spmatrix | np.ndarray) -> np.ndarray:
    """Weighted degree Σ_k a_ik of each node, (N,) (diagonal ignored)."""
    A = sp.csr_matrix(adjacency, dtype=float)
    return np.asarray(A.sum(axis=1)).ravel() - A.diagonal()


def laplacian(adjacency: sp.spmatrix | np.ndarray) -> sp.csr_matrix:
    """The graph Laplacian L = D − A (diagonal of A ignored), CSR."""
    A = sp.csr_matrix(adjacency, dtype=float)
    A = A - sp.diags(A.diagonal())
    return (sp.diags(np.asarray(A.sum(axis=1)).ravel()) - A).tocsr()
