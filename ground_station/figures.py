"""Figures of one mission (the paper's Fig. 1 and Fig. 2), drawn from a MissionSeries only.

Matplotlib's object API with the Agg canvas: each function builds its own ``Figure`` (never
pyplot, so no global figure registry to leak into) and the ``plot_*`` functions write a PNG and
release the figure. ``*_figure`` return the Figure for inspection.

Frames: positions are NED [m] (x North, y East, z Down); the 3-D z axis is inverted so that
down is drawn down. Time [s]. A tick k with ``connected[k]`` False is shaded over
[t_k, t_k + dt) and consecutive ticks are merged into one span ("links down").

Fleets of more than LINES_MAX vehicles: one line per vehicle and per pair would be unreadable
(and slow to draw), so each per-vehicle panel shows the fleet as a band (min to max over the
vehicles, gid ``fleet_band``), its median and the WORST vehicles (largest over the last 25 %),
the coordination panels the band of γ_first − γ_k and the worst pairs, and the trajectories are
coloured along a colour map by vehicle order with one legend entry per kind of line.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib as mpl
import matplotlib.axis  # noqa: F401 - mpl.axis.GRIDLINE_INTERPOLATION_STEPS
import matplotlib.patches as mpatches
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from analysis.outages import outage_intervals
from cpf.timeseries import MissionSeries

DPI = 120
ERRORS_SIZE_IN = (10.0, 8.0)
TRAJECTORIES_SIZE_IN = (14.0, 7.0)
FORMATION_EVERY_S = 50.0
LINKS_DOWN_GID = "links_down"
FORMATION_GID = "formation"
TRANSMISSIONS_GID = "transmissions"
DESIGNED_LAG_GID = "designed_lag"
FLEET_BAND_GID = "fleet_band"
LINES_MAX = 8            # vehicles drawn one line each; past it, a band and the worst ones
WORST = 3                # worst vehicles (or pairs) drawn over the band
TRAJECTORY_POINTS_MAX = 1000     # points a trajectory is drawn with past LINES_MAX vehicles
# titles at the top of their axes, placed once: matplotlib's automatic title position measures
# every tick label's box at each draw (half the errors figure's drawing time) to move a title
# only above top-side ticks, which these figures never have
TITLE_Y = 1.0


def new_figure(size_in: tuple[float, float]) -> Figure:
    """A figure of ``size_in`` (width, height) [in] at DPI, on the Agg canvas (no pyplot: safe in
    a thread or a worker process). Every figure module of the stack starts here."""
    fig = Figure(figsize=size_in, dpi=DPI)
    FigureCanvasAgg(fig)
    return fig


def save_figure(fig: Figure, path: str | Path) -> Path:
    """Write ``fig`` as a PNG at ``path`` (parents made), the pixel size fixed; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # no bbox "tight": the pixel size stays fixed; zlib level 1: a quarter of the encoding time
    fig.savefig(path, dpi=DPI, format="png", pil_kwargs={"compress_level": 1})
    fig.clear()
    return path


def vehicle_ids(ts: MissionSeries) -> list[str]:
    """The series' vehicle ids as strings (legend labels, metrics keys)."""
    return [str(v) for v in np.asarray(ts.ids).tolist()]


def formation_indices(t_s: np.ndarray, every_s: float = FORMATION_EVERY_S) -> np.ndarray:
    """Sample indices nearest to t_0, t_0 + every_s, t_0 + 2·every_s, … within the run."""
    t_s = np.asarray(t_s, dtype=float)
    if t_s.size == 0:
        return np.zeros(0, dtype=int)
    targets = np.arange(t_s[0], t_s[-1] + 1e-9, every_s)
    idx = np.clip(np.searchsorted(t_s, targets), 0, t_s.size - 1)
    prev = np.clip(idx - 1, 0, t_s.size - 1)
    nearer_prev = np.abs(t_s[prev] - targets) < np.abs(t_s[idx] - targets)
    return np.unique(np.where(nearer_prev, prev, idx))


# ----------------------------------------------------------------------------- Fig. 1


def trajectories_figure(ts: MissionSeries) -> Figure:
    """Fig. 1: desired paths (dashed), trajectories (solid), starts, formation lines; top view."""
    p = np.asarray(ts.p_ned_m, dtype=float)  # (K, N, 3)
    paths = np.asarray(ts.path_xyz_m, dtype=float)  # (N, S, 3)
    ids = vehicle_ids(ts)
    fig = new_figure(TRAJECTORIES_SIZE_IN)
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    ax2 = fig.add_subplot(1, 2, 2)
    many = len(ids) > LINES_MAX
    colours = _colours(len(ids))
    # past LINES_MAX vehicles the trajectories are drawn with at most TRAJECTORY_POINTS_MAX points
    line = p[::max(1, -(-len(p) // TRAJECTORY_POINTS_MAX))] if many else p

    for n, vid in enumerate(ids):
        c = colours[n]
        path_label, vehicle_label = ((f"path {vid}", f"vehicle {vid}") if not many else
                                     ("paths (dashed)", f"vehicles {ids[0]} … {ids[-1]} (solid, "
                                      "coloured by order)") if n == 0 else (None, None))
        ax3.plot(*paths[n].T, ls="--", lw=1.0, color=c, label=path_label)
        ax3.plot(*line[:, n].T, ls="-", lw=1.6, color=c, label=vehicle_label)
        ax2.plot(paths[n, :, 1], paths[n, :, 0], ls="--", lw=1.0, color=c, label=path_label)
        ax2.plot(line[:, n, 1], line[:, n, 0], ls="-", lw=1.6, color=c, label=vehicle_label)
    ax3.scatter(*p[0].T, marker="o", s=30 if not many else 12, color=colours)
    ax2.scatter(p[0, :, 1], p[0, :, 0], marker="o", s=36 if not many else 12, color=colours)

    for m, k in enumerate(formation_indices(ts.t_s)):
        label = f"formation every {FORMATION_EVERY_S:g} s" if m == 0 else None
        ax3.plot(*p[k].T, color="0.3", lw=0.7, marker=".", ms=3, gid=FORMATION_GID, label=label)
        ax2.plot(p[k, :, 1], p[k, :, 0], color="0.3", lw=0.7, marker=".", ms=3, gid=FORMATION_GID)

    ax3.scatter([], [], [], marker="o", color="k", label="start")
    ax3.set_xlabel("x [m] North")
    ax3.set_ylabel("y [m] East")
    ax3.set_zlabel("z [m] Down")
    ax3.invert_zaxis()
    handles, labels = ax3.get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 8), fontsize="small")
    ax3.set_title("3-D view")

    ax2.set_xlabel("y [m] East")
    ax2.set_ylabel("x [m] North")
    ax2.set_aspect("equal", adjustable="datalim")
    ax2.grid(True, lw=0.3)
    ax2.set_title("top view")

    fig.subplots_adjust(left=0.02, right=0.97, bottom=0.12, top=0.9, wspace=0.3)
    fig.suptitle(f"Trajectories — {ts.scenario_name}")
    return fig


def plot_trajectories(ts: MissionSeries, path: str | Path) -> Path:
    """Write Fig. 1 (see :func:`trajectories_figure`) as a PNG; returns the path."""
    return save_figure(trajectories_figure(ts), path)


# ----------------------------------------------------------------------------- Fig. 2


def _shade_outages(ax, intervals: list[tuple[float, float]]) -> None:
    """One ``axvspan(a, b)`` per outage, but the x data limits widened once for them all
    (``axvspan`` updates them per patch through a composite transform: 3 ms each)."""
    for m, (a, b) in enumerate(intervals):
        span = mpatches.Rectangle((a, 0.0), b - a, 1.0, color="0.85", lw=0, zorder=0,
                                  gid=LINKS_DOWN_GID, label="links down" if m == 0 else None)
        span.set_transform(ax.get_xaxis_transform(which="grid"))
        span.get_path()._interpolation_steps = mpl.axis.GRIDLINE_INTERPOLATION_STEPS
        ax.add_artist(span)
    if intervals:
        lo, hi = min(a for a, _ in intervals), max(b for _, b in intervals)
        ax.update_datalim([(lo, 0.0), (hi, 0.0)], updatey=False)
        ax._request_autoscale_view("x")


def _log_or_linear(ax, values: np.ndarray) -> None:
    if np.any(np.asarray(values) > 0):
        ax.set_yscale("log", nonpositive="mask")


def errors_figure(ts: MissionSeries, e_expected_m: float | None = None) -> Figure:
    """Fig. 2: (a) ‖e_i‖, (b) path distance (log), (c) γ_1k := γ_first − γ_k with the link
    outages shaded (and, in event-triggered mode, each vehicle's transmissions as a rug at the
    foot), (d) |γ_1k| (log), same shading. Axes order: a, b, c, d."""
    t = np.asarray(ts.t_s, dtype=float)
    gamma = np.asarray(ts.gamma, dtype=float)
    e_norm = np.asarray(ts.e_norm_m, dtype=float)
    dist = np.asarray(ts.path_distance_m, dtype=float)
    ids = vehicle_ids(ts)
    intervals = outage_intervals(t, ts.connected, ts.dt_s)

    fig = new_figure(ERRORS_SIZE_IN)
    # fixed margins (the constrained layout engine measured every text: half the drawing time)
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.07, top=0.91, wspace=0.25, hspace=0.18)
    axes = fig.subplots(2, 2, sharex=True)
    ax_e, ax_d, ax_g, ax_gl = axes[0, 0], axes[0, 1], axes[1, 0], axes[1, 1]

    first = ids[0] if ids else ""
    gam = gamma[:, :1] - gamma[:, 1:]  # (K, N-1): γ_first − γ_k
    lost = ts.lost_at()           # a vehicle lost on the way: its lines end in an x
    if len(ids) <= LINES_MAX:
        for n, vid in enumerate(ids):
            c = f"C{n % 10}"
            mark = f" (lost at {t[lost[n] - 1] + ts.dt_s:g} s)" if n in lost else ""
            ax_e.plot(t, e_norm[:, n], color=c, lw=1.2, label=f"‖e_{vid}‖{mark}")
            ax_d.plot(t, dist[:, n], color=c, lw=1.2, label=f"vehicle {vid}{mark}")
            if n in lost:
                k = lost[n] - 1
                ax_e.plot([t[k]], [e_norm[k, n]], marker="x", ms=9, mew=2, color=c)
                ax_d.plot([t[k]], [dist[k, n]], marker="x", ms=9, mew=2, color=c)
        for n, vid in enumerate(ids[1:], start=1):
            c = f"C{n % 10}"
            ax_g.plot(t, gam[:, n - 1], color=c, lw=1.2, label=f"γ{first}{vid}")
            ax_gl.plot(t, np.abs(gam[:, n - 1]), color=c, lw=1.2, label=f"|γ{first}{vid}|")
    else:
        _fleet_band(ax_e, t, e_norm, ids, "‖e_{}‖")
        _fleet_band(ax_d, t, dist, ids, "vehicle {}")
        _fleet_band(ax_g, t, gam, ids[1:], f"γ{first}{{}}", worst_of=np.abs(gam), median=False)
        spread = gamma.max(axis=1) - gamma.min(axis=1)
        ax_gl.plot(t, np.abs(gam).max(axis=1), color="C3", lw=1.2,
                   label=f"max_k |γ{first}k| (worst pair with {first})")
        ax_gl.plot(t, spread, color="k", lw=0.9, ls="--",
                   label=f"max_ij |γi − γj| (all {len(ids) * (len(ids) - 1) // 2} pairs)")
        ax_gl.plot(t, np.median(np.abs(gam), axis=1), color="0.4", lw=1.0,
                   label=f"median_k |γ{first}k|")
    if e_expected_m is not None:
        ax_e.axhline(e_expected_m, color="k", ls="--", lw=0.9, gid=DESIGNED_LAG_GID,
                     label=f"designed lag ‖Mδ‖/k_e = {e_expected_m:.2f} m")
    ax_e.set_ylabel("‖e_i‖ [m]")
    ax_e.set_title("(a) path-following error", y=TITLE_Y)
    ax_d.set_ylabel("distance to path [m]")
    ax_d.set_title("(b) distance to the path", y=TITLE_Y)
    _log_or_linear(ax_d, dist)

    ax_g.axhline(0.0, color="k", lw=0.5)
    ax_g.set_ylabel("coordination error [-]")
    ax_g.set_title(f"(c) γ{first}k := γ{first} − γk", y=TITLE_Y)
    ax_gl.set_ylabel("|coordination error| [-]")
    ax_gl.set_title("(d) same, log scale", y=TITLE_Y)
    _log_or_linear(ax_gl, np.abs(gam))
    for ax in (ax_g, ax_gl):
        _shade_outages(ax, intervals)
    _mark_transmissions(ax_g, t, np.asarray(ts.sent, dtype=bool)[:, :LINES_MAX], ids[:LINES_MAX])

    for ax in (ax_e, ax_d, ax_g, ax_gl):
        ax.grid(True, lw=0.3)
        ax.legend(loc="upper right", fontsize="small")
    for ax in (ax_g, ax_gl):
        ax.set_xlabel("t [s]")
    fig.suptitle(f"Errors — {ts.scenario_name}")
    return fig


def _colours(n: int) -> list:
    """One colour per vehicle: the default cycle up to LINES_MAX, a colour map past it."""
    if n <= LINES_MAX:
        return [f"C{k % 10}" for k in range(n)]
    return [mpl.colormaps["viridis"](k / (n - 1)) for k in range(n)]


def _fleet_band(ax, t: np.ndarray, values: np.ndarray, ids, label: str,
                worst_of: np.ndarray | None = None, median: bool = True) -> None:
    """values (K, M) over M vehicles (or pairs) ``ids``: the min-max band, the median and the
    WORST columns by their largest ``worst_of`` (default ``values``) over the last 25 %."""
    if values.shape[1] == 0:
        return
    ax.fill_between(t, values.min(axis=1), values.max(axis=1), color="0.75", lw=0, alpha=0.7,
                    gid=FLEET_BAND_GID, label=f"all {values.shape[1]}: min to max")
    if median:
        ax.plot(t, np.median(values, axis=1), color="0.35", lw=1.0, label="median")
    score = np.nan_to_num(np.abs(worst_of if worst_of is not None else values)[
        int(0.75 * len(t)):].max(axis=0, initial=0.0), nan=np.inf)
    for rank, col in enumerate(np.argsort(-score, kind="stable")[:WORST]):
        ax.plot(t, values[:, col], color=f"C{rank + 1}", lw=1.2,
                label=label.format(ids[col]) + (" (worst)" if rank == 0 else ""))


def _mark_transmissions(ax, t: np.ndarray, sent: np.ndarray, ids) -> None:
    """A rug at the foot of the axes: one mark per coordination packet each vehicle sent, one
    row per vehicle (drawn only when some vehicle skipped a tick: event-triggered mode)."""
    if sent.size == 0 or sent.all():
        return
    for n, vid in enumerate(ids):
        at = t[sent[:, n]]
        ax.plot(at, np.full(at.shape, 0.03 + 0.035 * n), ls="none", marker="|", ms=5,
                color=f"C{n % 10}", transform=ax.get_xaxis_transform(), gid=TRANSMISSIONS_GID,
                label=f"sent by {vid}" if n == 0 else None)


def plot_errors(ts: MissionSeries, path: str | Path, e_expected_m: float | None = None) -> Path:
    """Write Fig. 2 (see :func:`errors_figure`) as a PNG; returns the path. ``e_expected_m``:
    the designed steady along-track lag ‖Mδ‖/k_e [m], drawn on (a) as the reference ‖e‖
    settles to (it is the PF law's design, not a steady-state error)."""
    return save_figure(errors_figure(ts, e_expected_m), path)
