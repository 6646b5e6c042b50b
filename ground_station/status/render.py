"""The ``cpf gs status`` table (rich): one header block and a row per vehicle."""

from __future__ import annotations

from ground_station.status.model import FleetStatus


def renderable(snap: FleetStatus):
    """A rich renderable: one header block and the vehicle table."""
    from rich.console import Group
    from rich.markup import escape
    from rich.table import Table
    from rich.text import Text

    def yes(flag: bool) -> str:
        return "[green]up[/]" if flag else "[red]down[/]"

    cut = ", ".join(f"{i}-{j}" for i, j in snap.cut) or "none"
    model = escape(snap.link_model or snap.links_error or "link model unknown")
    head = Text.from_markup(
        f"fleet [bold]{escape(snap.fleet)}[/] at {escape(', '.join(snap.endpoints))}"
        f"   netem {yes(snap.netem_alive)}   recorder {yes(snap.recorder_alive)}   cut edges: {cut}\n"
        f"{model}\n"
        f"max |gamma_i - gamma_j| = {_fmt(snap.coordination_error, '.3g')}"
        + (f" at t = {snap.coordination_t_s:.1f} s" if snap.coordination_t_s is not None else ""))
    table = Table(show_lines=False)
    for col in ("id", "agent", "plant", "k", "t s", "gamma", "rate 1/s", "|e| m", "heard (age s)",
                "silent (age s)", "tx (saved)", "overruns"):
        table.add_column(col, no_wrap=True, justify="left" if col in (
            "agent", "plant", "heard (age s)", "silent (age s)") else "right")
    for v in snap.vehicles:
        if v.alive:
            agent = "[green]alive[/]"
        elif v.outcome == "finished":
            agent = "[blue]finished[/]"
        elif v.outcome == "diverged":
            agent = "[red]DIVERGED[/]"
        else:
            agent = "[red]LOST[/]" if v.lost else "[yellow]absent[/]"

        def ages(ids) -> str:
            return " ".join(f"{j} ({v.ages_s[j]:.2f})" if j in v.ages_s else str(j) for j in ids) or "-"

        silent = [j for j in sorted(v.ages_s) if j not in v.heard]
        tx = "-" if v.packets_sent is None else (
            f"{v.transmit_mode or '?'} {v.packets_sent} ({_fmt(v.packets_saved, '.0%')})")
        table.add_row(str(v.vehicle), agent, yes(v.plant_alive), _fmt(v.k, "d"), _fmt(v.t_s, ".1f"),
                      _fmt(v.gamma, ".4f"), _fmt(v.gamma_dot, ".4f"), _fmt(v.e_norm_m, ".3f"),
                      ages(v.heard), ages(silent), tx, _fmt(v.overruns, "d"))
    estimators = sorted({v.estimator for v in snap.vehicles if v.estimator})
    if estimators:
        head.append(f"\nneighbour estimator: {', '.join(estimators)}")
    return Group(head, table)


def _fmt(value, spec: str) -> str:
    return "-" if value is None else format(value, spec)
