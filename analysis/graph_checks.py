"""Communication graphs fit for certification, and the link subsets of a graph whose links fail.

Links of the given graph can fail, so the switching parameter p ranges over all subsets of its
edges: P_c are the subsets whose graph on all n vehicles is connected, P_dc the others (the empty
set included).
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Sequence

from cpf.errors import GraphError
from cpf.graph import Edge, is_connected, normalize_edges, parse_edges

MAX_EDGES = 16  # 2^16 link subsets is the most we enumerate


def check_graph(
    edges: Iterable[Sequence[int]] | str, ids: Sequence[int] | None = None
) -> tuple[tuple[int, ...], tuple[Edge, ...]]:
    """(ids, edges) of a usable graph, or GraphError saying why not.

    ids default to the sorted ids appearing in the edges. Refused: fewer than 2 vehicles,
    more than MAX_EDGES links, edges to ids not in ``ids``, a disconnected graph.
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
    if len(edges) > MAX_EDGES:
        raise GraphError(
            f"the graph has {len(edges)} links: certification enumerates all 2^m link subsets "
            f"and is limited to m <= {MAX_EDGES}"
        )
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


def link_subsets(
    ids: Sequence[int], edges: Sequence[Edge]
) -> tuple[tuple[tuple[Edge, ...], ...], tuple[tuple[Edge, ...], ...]]:
    """(P_c, P_dc): all subsets of ``edges`` whose graph on ``ids`` is / is not connected."""
    P_c, P_dc = [], []
    for k in range(len(edges) + 1):
        for p in itertools.combinations(edges, k):
            (P_c if connected_on(ids, p) else P_dc).append(p)
    return tuple(P_c), tuple(P_dc)
