"""The ``cpf gs status`` table (rich): a header block, the alarms, and a row per vehicle, laid
out for the terminal's width.

Every row always shows the vehicle's id, its agent's state (alive, LOST, finished, DIVERGED,
absent), its tick k, |e| and its link state (who it hears, who has gone silent and for how
long); the other columns (plant, t, gamma, rate, packets, overruns) are added, most useful
first, while they fit. Nothing is cut to ``…``: at 80 columns an operator reads the five that
matter.
"""

from __future__ import annotations

from dataclasses import dataclass

from ground_station.status.model import FleetStatus, VehicleStatus

BORDER = 3          # a column's padding and rule in a rich table [characters]
RECENT_CLEARED = 3  # cleared alarms shown under the raised ones


@dataclass(frozen=True)
class Column:
    header: str
    cells: tuple[str, ...]      # rich markup
    right: bool = True          # justified right (numbers)

    def width(self) -> int:
        from rich.text import Text

        return max([len(self.header)] + [Text.from_markup(c).cell_len for c in self.cells])


def _fmt(value, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def agent_state(v: VehicleStatus) -> str:
    if v.alive and v.operator is not None:       # the operator's hold or abort: zero thrust
        return "[yellow]HELD[/]" if v.operator == "hold" else "[red]ABORTED[/]"
    if v.alive:
        return "[green]alive[/]"
    if v.outcome == "finished":
        return "[blue]finished[/]"
    if v.outcome == "diverged":
        return "[red]DIVERGED[/]"
    return "[red]LOST[/]" if v.lost else "[yellow]absent[/]"


def link_state(v: VehicleStatus) -> str:
    """Who the vehicle hears now, and who has gone silent with the age of their newest packet:
    ``hears 2 3 · silent 1 (12.3 s)``."""
    heard = " ".join(str(j) for j in v.heard)
    silent = [j for j in sorted(v.ages_s) if j not in v.heard]
    parts = [f"hears {heard}" if heard else "[yellow]hears none[/]"]
    if silent:
        parts.append("[red]silent " + " ".join(f"{j} ({v.ages_s[j]:.3g} s)" for j in silent) + "[/]")
    return " · ".join(parts) if v.k is not None else "-"


def _columns(snap: FleetStatus) -> tuple[list[Column], list[Column]]:
    """(the columns every row has, the others in the order they are added)."""
    vs = snap.vehicles

    def col(header, fn, right=True):
        return Column(header, tuple(fn(v) for v in vs), right)

    def tx(v: VehicleStatus) -> str:
        return "-" if v.packets_sent is None else (
            f"{v.transmit_mode or '?'} {v.packets_sent} ({_fmt(v.packets_saved, '.0%')})")

    required = [col("id", lambda v: str(v.vehicle)), col("agent", agent_state, False),
                col("k", lambda v: _fmt(v.k, "d")), col("|e| m", lambda v: _fmt(v.e_norm_m, ".3f")),
                col("links", link_state, False)]
    optional = [col("plant", lambda v: "[green]up[/]" if v.plant_alive else "[red]down[/]", False),
                col("t s", lambda v: _fmt(v.t_s, ".1f")),
                col("gamma", lambda v: _fmt(v.gamma, ".4f")),
                col("rate 1/s", lambda v: _fmt(v.gamma_dot, ".4f")),
                col("overruns", lambda v: _fmt(v.overruns, "d")),
                col("tx (saved)", tx, False)]
    return required, optional


def fit_columns(snap: FleetStatus, width: int) -> list[Column]:
    """The required columns, then each optional one that still fits in ``width``, in the
    table's order."""
    required, optional = _columns(snap)
    chosen = list(required)
    used = 1 + sum(c.width() + BORDER for c in chosen)
    for c in optional:
        if used + c.width() + BORDER <= width:
            chosen.append(c)
            used += c.width() + BORDER
    order = ["id", "agent", "plant", "k", "t s", "gamma", "rate 1/s", "|e| m", "links",
             "tx (saved)", "overruns"]
    return sorted(chosen, key=lambda c: order.index(c.header))


def alarm_lines(snap: FleetStatus) -> list[str]:
    """The alarms block (markup): what is watched, each alarm raised, the latest cleared."""
    from rich.markup import escape

    if snap.alarm_rules is None:
        return []
    lines = [f"alarms ({escape(snap.alarm_rules)}): "
             + (f"[bold red]{len(snap.alarms)} raised[/]" if snap.alarms else "[green]none raised[/]")]
    lines += [f"  [red]ALARM[/] since t = {a.since_t_s:.1f} s: {escape(a.what)}" for a in snap.alarms]
    cleared = [e for e in snap.alarm_events if e.state == "cleared"][-RECENT_CLEARED:]
    lines += [f"  cleared at t = {e.t_s:.1f} s: {escape(e.what)}" for e in cleared]
    return lines


class StatusView:
    """A snapshot as a rich renderable that lays itself out for the width it is given."""

    def __init__(self, snap: FleetStatus) -> None:
        self.snap = snap

    def __rich_console__(self, console, options):
        from rich.markup import escape
        from rich.table import Table
        from rich.text import Text

        snap = self.snap

        def yes(flag: bool) -> str:
            return "[green]up[/]" if flag else "[red]down[/]"

        cut = ", ".join(f"{i}-{j}" for i, j in snap.cut) or "none"
        model = escape(snap.link_model or snap.links_error or "link model unknown")
        head = [f"fleet [bold]{escape(snap.fleet)}[/] at {escape(', '.join(snap.endpoints))}",
                f"netem {yes(snap.netem_alive)}   recorder {yes(snap.recorder_alive)}   "
                f"cut edges: {cut}", model,
                f"max |gamma_i - gamma_j| = {_fmt(snap.coordination_error, '.3g')}"
                + (f" at t = {snap.coordination_t_s:.1f} s" if snap.coordination_t_s is not None else "")]
        estimators = sorted({v.estimator for v in snap.vehicles if v.estimator})
        if estimators:
            head.append(f"neighbour estimator: {', '.join(estimators)}")
        yield Text.from_markup("\n".join(head + alarm_lines(snap)))
        table = Table(show_lines=False)
        columns = fit_columns(snap, options.max_width)
        for c in columns:
            table.add_column(c.header, no_wrap=c.header != "links",
                             justify="right" if c.right else "left")
        for n in range(len(snap.vehicles)):
            table.add_row(*(c.cells[n] for c in columns))
        yield table


def renderable(snap: FleetStatus) -> StatusView:
    """A rich renderable: the header block, the alarms and the vehicle table."""
    return StatusView(snap)
