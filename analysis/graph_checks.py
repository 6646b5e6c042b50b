"""Communication graphs fit for certification, and the link subsets of a graph whose links fail.

Links of the given graph can fail, so the switching parameter p ranges over all subsets of its
edges: P_c are the subsets whose graph on all n vehicles is connected, P_dc the others (the empty
set included). Enumerating them costs 2^E (E links): only the LMIs (13) over every subset need it
(``link_subsets``, at most MAX_EDGES links); eq. (14) does without (analysis.eq14), and a mission
certifies over the topologies it visited (``visited_topologies``).
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from cpf.errors import GraphError
from cpf.graph import Edge, is_connected, normalize_edges, parse_edges

MAX_EDGES = 16  # 2^16 link subsets is the most we enumerate


def check_graph(
    edges: Iterable[Sequence[int]] | str, ids: Sequence[int] | None = None
) -> tuple[tuple[int, ...], tuple[Edge, ...]]:
    """(ids, edges) of a usable graph, or GraphError saying why not.

    ids default to the sorted ids appearing in the edges. Refused: fewer than 2 vehicles,
    edges to ids not in ``ids``, a disconnected graph.
    """
    edges = parse_edges(edges) if isinstance(edges, str) else normalize_edges(edges)
    if ids is None:
        ids = tuple(sorted({v for e in edges for v in e}))
    else:
        ids = tuple(int(v) for v in ids)
        if len(set(ids)) != len(ids):
            raise GraphError(f"vehicle ids {list(ids)} contain duplicates")
        ids = tuple(sorted(ids))
        unknown = sorted({v for e in edges for v in e} - set(ids))
        if unknown:
            raise GraphError(f"edges name vehicles {unknown} that are not in ids {list(ids)}")
    if len(ids) < 2:
        raise GraphError(f"coordination needs at least 2 vehicles, the graph has {len(ids)}")
    if not connected_on(ids, edges):
        raise GraphError(
            f"the graph on vehicles {list(ids)} with links "
            f"{', '.join(f'{i}-{j}' for i, j in edges) or 'none'} is disconnected: "
            "no gains can coordinate it"
        )
    return ids, edges


def connected_on(ids: Sequence[int], edges: Iterable[Edge]) -> bool:
    """True if the graph on vehicles ``ids`` with links ``edges`` (pairs of ids) is connected."""
    index = {v: k for k, v in enumerate(ids)}
    return is_connected(len(ids), [(index[i], index[j]) for i, j in edges])


def check_enumerable(edges: Sequence[Edge]) -> None:
    """GraphError unless the 2^E link subsets of ``edges`` can be enumerated (E <= MAX_EDGES)."""
    if len(edges) > MAX_EDGES:
        raise GraphError(
            f"the graph has {len(edges)} links: the LMIs (13) over every link subset enumerate "
            f"2^{len(edges)} subsets and are limited to {MAX_EDGES} links (eq. (14) and a "
            f"mission's visited topologies are not)")


def link_subsets(
    ids: Sequence[int], edges: Sequence[Edge]
) -> tuple[tuple[tuple[Edge, ...], ...], tuple[tuple[Edge, ...], ...]]:
    """(P_c, P_dc): all subsets of ``edges`` whose graph on ``ids`` is / is not connected, by
    size then in ``itertools.combinations`` order. GraphError past MAX_EDGES links."""
    check_enumerable(edges)
    P_c, P_dc = [], []
    for k in range(len(edges) + 1):
        for p in itertools.combinations(edges, k):
            (P_c if connected_on(ids, p) else P_dc).append(p)
    return tuple(P_c), tuple(P_dc)


@dataclass(frozen=True)
class Topologies:
    """The link subsets a certificate covers: P_c (connected) and P_dc (disconnected), each a
    tuple of edge tuples. visited: these are the topologies one mission visited (switching
    among them only is covered), not every subset of the graph's E links."""

    P_c: tuple[tuple[Edge, ...], ...]
    P_dc: tuple[tuple[Edge, ...], ...]
    visited: bool
    n_edges: int

    @property
    def count(self) -> int:
        return len(self.P_c) + len(self.P_dc)

    @property
    def covers_all(self) -> bool:
        """Every one of the 2^E link subsets is in the set."""
        return self.count == 2 ** self.n_edges


def all_topologies(ids: Sequence[int], edges: Sequence[Edge]) -> Topologies:
    """Every link subset (``link_subsets``; GraphError past MAX_EDGES links)."""
    P_c, P_dc = link_subsets(ids, edges)
    return Topologies(P_c, P_dc, visited=False, n_edges=len(edges))


def visited_topologies(ids: Sequence[int], edges: Sequence[Edge], columns: Sequence[Edge],
                       edge_up: np.ndarray) -> Topologies:
    """The distinct topologies of a run: the rows of ``edge_up`` (K, E') bool, column e for
    edge ``columns[e]`` (an edge up when heard both ways, cpf.timeseries.assembly.link_state),
    as link subsets of ``edges``; in the order of ``link_subsets`` (by size, then
    combinations order), so that a run that visited every subset gives the same list."""
    edge_up = np.asarray(edge_up, dtype=bool)
    columns = [tuple(sorted((int(i), int(j)))) for i, j in columns]
    if edge_up.ndim != 2 or edge_up.shape[1] != len(columns):
        raise ValueError(f"edge_up: expected shape (K, {len(columns)}), got {edge_up.shape}")
    position = {e: k for k, e in enumerate(edges)}
    missing = [e for e in columns if e not in position]
    if missing:
        raise GraphError(f"the run's links {missing} are not edges of the graph")
    order = [position[e] for e in columns]
    rows = np.unique(edge_up, axis=0) if edge_up.shape[0] else np.zeros((0, len(columns)), bool)
    subsets = {tuple(sorted(order[c] for c in np.flatnonzero(row))) for row in rows}
    # combinations order within a size is the lexicographic order of the index tuples
    P_c, P_dc = [], []
    for idx in sorted(subsets, key=lambda s: (len(s), s)):
        p = tuple(edges[k] for k in idx)
        (P_c if connected_on(ids, p) else P_dc).append(p)
    return Topologies(tuple(P_c), tuple(P_dc), visited=True, n_edges=len(edges))
