"""Communication graphs: edges, Laplacians, connectivity (section II, Lemma 1).

Vehicles are identified by positive integer ids; matrices are indexed by position in the
sorted id list. Edges are undirected pairs (i, j) with i < j.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence

import numpy as np

from cpf.errors import GraphError

Edge = tuple[int, int]
MAX_VEHICLE_ID = 65535          # ids travel as 16-bit numbers (cpf.wire)


def normalize_edges(edges: Iterable[Sequence[int]]) -> tuple[Edge, ...]:
    """Sorted, de-duplicated undirected edges; refuses self-loops."""
    out = set()
    for edge in edges:
        i, j = int(edge[0]), int(edge[1])
        if i == j:
            raise GraphError(f"edge {i}-{j}: a vehicle cannot link to itself")
        out.add((min(i, j), max(i, j)))
    return tuple(sorted(out))


def parse_edges(text: str) -> tuple[Edge, ...]:
    """Parse ``"1-2,2-3"`` into edges; raises GraphError naming the bad item."""
    edges = []
    for item in text.split(","):
        item = item.strip()
        if not item:
            continue
        parts = item.split("-")
        shown = item if len(item) <= 40 else item[:37] + "..."
        if len(parts) != 2 or not all(re.fullmatch(r"[0-9]+", p.strip()) for p in parts):
            raise GraphError(f"edge {shown!r}: expected two vehicle ids like 1-2")
        ids = [int(p) if len(p.strip()) <= 6 else MAX_VEHICLE_ID + 1 for p in parts]
        if not all(1 <= vid <= MAX_VEHICLE_ID for vid in ids):
            raise GraphError(f"edge {shown!r}: vehicle ids are 1-{MAX_VEHICLE_ID}")
        edges.append((ids[0], ids[1]))
    if not edges:
        raise GraphError("no edges given")
    return normalize_edges(edges)


def laplacian(ids: Sequence[int], edges: Iterable[Edge]) -> np.ndarray:
    """Graph Laplacian L (n, n) of the undirected graph on ``ids``."""
    index = {vid: k for k, vid in enumerate(ids)}
    L = np.zeros((len(ids), len(ids)))
    for i, j in edges:
        a, b = index[i], index[j]
        L[a, b] -= 1.0
        L[b, a] -= 1.0
        L[a, a] += 1.0
        L[b, b] += 1.0
    return L


def is_connected(n: int, edge_index_pairs: Iterable[tuple[int, int]]) -> bool:
    """True if the graph on vertices 0..n-1 with these index pairs is connected."""
    parent = list(range(n))

    def find(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    components = n
    for a, b in edge_index_pairs:
        ra, rb = find(a), find(b)
        if ra != rb:
            parent[ra] = rb
            components -= 1
    return components <= 1


def connected_rows(n: int, edge_index_pairs: Sequence[tuple[int, int]],
                   edge_up: np.ndarray) -> np.ndarray:
    """(K,) bool: whether the graph on vertices 0..n-1 with the edges up in row k of
    ``edge_up`` (K, E) bool, column e for edge_index_pairs[e], is connected. Distinct rows are
    evaluated once."""
    edge_up = np.asarray(edge_up, dtype=bool)
    pairs = [(int(a), int(b)) for a, b in edge_index_pairs]
    if edge_up.ndim != 2 or edge_up.shape[1] != len(pairs):
        raise ValueError(
            f"edge_up: expected shape (K, {len(pairs)}) for {len(pairs)} edges,"
            f" got {edge_up.shape}"
        )
    if edge_up.shape[0] == 0:
        return np.zeros(0, dtype=bool)
    rows, inverse = np.unique(edge_up, axis=0, return_inverse=True)
    by_row = np.array([is_connected(n, [p for p, up in zip(pairs, row) if up]) for row in rows],
                      dtype=bool)
    return by_row[inverse.reshape(-1)]


def M_bar(n: int) -> np.ndarray:
    """An orthonormal basis of 1-perp: M_bar (n, n-1), M_bar' 1 = 0, M_bar' M_bar = I (Lemma 1)."""
    if n < 2:
        raise GraphError("coordination needs at least two vehicles")
    from scipy.linalg import null_space      # here: scipy.linalg costs every process ~0.2 s to import

    return null_space(np.ones((1, n)))
