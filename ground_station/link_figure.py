"""The link graph of one mission over time (``links.png``), drawn from a MissionSeries only.

One row per undirected edge i–j of the communication graph: the edge is *up* over
[t_k, t_k + dt) when ``edge_up[k]`` (heard both ways at tick k), *down* otherwise; below, the
strip of the whole graph: *connected* when ``connected[k]``, *disconnected* (χ_k = 1) otherwise.
Consecutive ticks in the same state are merged into one bar. The title carries α̂ and T0 of
eq. (5) as measured (analysis.metrics); they are passed in, not recomputed here.

Matplotlib's object API on the Agg canvas, like ground_station.figures. Time [s].
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Patch

from cpf.timeseries import MissionSeries
from analysis.outages import true_intervals
from ground_station.figures import new_figure, save_figure

LINKS_ROW_IN = 0.45            # figure height per row [in]
LINKS_WIDTH_IN = 12.0
UP_COLOR, DOWN_COLOR = "tab:green", "tab:red"
EDGE_UP_GID, EDGE_DOWN_GID = "edge_up", "edge_down"
CONNECTED_GID, DISCONNECTED_GID = "connected", "disconnected"


def edge_label(edge) -> str:
    i, j = (int(v) for v in edge)
    return f"{i}–{j}"


def link_rows(ts: MissionSeries) -> list[tuple[str, list[tuple[float, float]], list[tuple[float, float]]]]:
    """(label, up intervals, down intervals) [s] per edge, then ("graph", connected,
    disconnected) for the whole graph; the figure draws exactly these."""
    t = np.asarray(ts.t_s, dtype=float)
    dt = ts.dt_s
    edge_up = np.asarray(ts.edge_up, dtype=bool).reshape(t.size, -1)
    rows = []
    for e, edge in enumerate(np.asarray(ts.edges).reshape(-1, 2)):
        up = edge_up[:, e]
        rows.append((edge_label(edge), true_intervals(t, up, dt), true_intervals(t, ~up, dt)))
    connected = np.asarray(ts.connected, dtype=bool)
    rows.append(("graph", true_intervals(t, connected, dt), true_intervals(t, ~connected, dt)))
    return rows


def _fmt(value, unit: str = "") -> str:
    return "n/a" if value is None else f"{value:.3g}{unit}"


def links_figure(ts: MissionSeries, *, alpha_hat: float | None, T0_s: float | None) -> Figure:
    """Edge up/down raster (one row per edge) over the connected/disconnected strip; α̂ [-] and
    T0 [s] (eq. 5, as measured) in the title."""
    rows = link_rows(ts)
    edge_rows, (_, conn, disc) = rows[:-1], rows[-1]
    t = np.asarray(ts.t_s, dtype=float)
    t_end = float(t[-1] + ts.dt_s) if t.size else 1.0
    t_start = float(t[0]) if t.size else 0.0

    n_edges = len(edge_rows)
    fig = new_figure((LINKS_WIDTH_IN, 1.6 + LINKS_ROW_IN * (n_edges + 1.5)))
    fig.set_layout_engine("constrained")
    ax_e, ax_c = fig.subplots(2, 1, sharex=True,
                              gridspec_kw={"height_ratios": [max(n_edges, 1), 1.2]})

    def spans(intervals):
        return [(a, b - a) for a, b in intervals]

    for r, (label, up, down) in enumerate(edge_rows):
        y = n_edges - 1 - r                              # first edge on top
        ax_e.broken_barh(spans(up), (y - 0.35, 0.7), facecolors=UP_COLOR, gid=EDGE_UP_GID)
        ax_e.broken_barh(spans(down), (y - 0.35, 0.7), facecolors=DOWN_COLOR, alpha=0.35,
                         gid=EDGE_DOWN_GID)
    ax_e.set_yticks(range(n_edges), [lab for lab, _, _ in reversed(edge_rows)])
    ax_e.set_ylim(-0.6, n_edges - 0.4)
    ax_e.set_ylabel("edge (heard both ways)")
    ax_e.legend(handles=[Patch(color=UP_COLOR, label="up"),
                         Patch(color=DOWN_COLOR, alpha=0.35, label="down")],
                loc="upper left", bbox_to_anchor=(1.005, 1.0), fontsize="small")

    ax_c.broken_barh(spans(conn), (-0.35, 0.7), facecolors=UP_COLOR, gid=CONNECTED_GID)
    ax_c.broken_barh(spans(disc), (-0.35, 0.7), facecolors="0.55", gid=DISCONNECTED_GID)
    ax_c.set_yticks([0], ["graph"])
    ax_c.set_ylim(-0.6, 0.6)
    ax_c.legend(handles=[Patch(color=UP_COLOR, label="connected"),
                         Patch(color="0.55", label="disconnected (χ = 1)")],
                loc="upper left", bbox_to_anchor=(1.005, 1.0), fontsize="small")
    ax_c.set_xlabel("t [s]")
    ax_c.set_xlim(t_start, t_end)
    for ax in (ax_e, ax_c):
        ax.grid(True, axis="x", lw=0.3)
    fig.suptitle(f"Links — {ts.scenario_name}: α̂ = {_fmt(alpha_hat)}, T0 = {_fmt(T0_s, ' s')}")
    return fig


def plot_links(ts: MissionSeries, path: str | Path, *, alpha_hat: float | None,
               T0_s: float | None) -> Path:
    """Write the link figure (see :func:`links_figure`) as a PNG; returns the path."""
    return save_figure(links_figure(ts, alpha_hat=alpha_hat, T0_s=T0_s), path)
