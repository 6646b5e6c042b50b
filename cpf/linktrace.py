"""The link trace: what a sea trial's modem logs give, one row per packet and directed edge.

CSV with a header naming (at least) these columns, in any order::

    t_s       when the packet was sent [s, mission time]
    src, dst  sender and receiver vehicle ids (a directed edge of the communication graph)
    delivered 1 if dst received it, 0 if not
    delay_s   how long it took to arrive [s] (any value on a lost packet)

Rows are sorted by t_s (non-decreasing). netem's ``trace`` model replays it: a packet sent on
src -> dst at t takes the fate of the last row of that edge at or before t (so a trace exported
from a run, which has a row per packet, reproduces the run's deliveries exactly); before an
edge's first row, or on an edge with no rows, packets are lost. ``cpf gs links export`` writes
this format from a recording's link events.

This module is the format's one home: netem reads it, the ground station writes it.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from cpf.errors import ConfigError

COLUMNS = ("t_s", "src", "dst", "delivered", "delay_s")


@dataclass(frozen=True)
class EdgeTrace:
    """The rows of one directed edge, sorted by time."""

    t_s: tuple[float, ...]
    delivered: tuple[bool, ...]
    delay_s: tuple[float, ...]


def read_trace(path: str | Path, edges: Iterable[tuple[int, int]] | None = None,
               key: str = "link.file") -> dict[tuple[int, int], EdgeTrace]:
    """Read and validate a trace; ``edges`` (undirected) are the communication graph's. Raises
    ConfigError naming ``key``, the file, the line and the reason."""
    path = Path(path)
    where = f"{key}: {path}"
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(f"{where}: cannot read ({exc.strerror})") from None
    reader = csv.DictReader(text.splitlines())
    header = [h.strip() for h in (reader.fieldnames or [])]
    missing = [c for c in COLUMNS if c not in header]
    if missing:
        raise ConfigError(f"{where}: missing column(s) {', '.join(missing)} "
                          f"(a trace has {', '.join(COLUMNS)})")
    allowed = None if edges is None else {tuple(sorted(e)) for e in edges}
    rows: dict[tuple[int, int], list] = {}
    last_t = -math.inf
    for line, raw in enumerate(reader, start=2):
        row = {k.strip(): (v or "").strip() for k, v in raw.items() if k is not None}
        try:
            t, src, dst = float(row["t_s"]), int(row["src"]), int(row["dst"])
            delivered, delay = int(row["delivered"]), float(row["delay_s"] or "0")
        except ValueError:
            raise ConfigError(f"{where} line {line}: not a number in {row}") from None
        if not (math.isfinite(t) and math.isfinite(delay)) or delay < 0 or delivered not in (0, 1):
            raise ConfigError(f"{where} line {line}: t_s and delay_s must be finite, delay_s >= 0, "
                              f"delivered 0 or 1")
        if t < last_t:
            raise ConfigError(f"{where} line {line}: t_s = {t} is before the previous row's "
                              f"{last_t}: rows must be sorted by t_s")
        last_t = t
        if src == dst or (allowed is not None and (min(src, dst), max(src, dst)) not in allowed):
            raise ConfigError(f"{where} line {line}: edge {src}-{dst} is not in graph.edges")
        rows.setdefault((src, dst), []).append((t, bool(delivered), delay))
    return {e: EdgeTrace(tuple(r[0] for r in rs), tuple(r[1] for r in rs), tuple(r[2] for r in rs))
            for e, rs in rows.items()}


def write_trace(path: str | Path, rows: Iterable[tuple[float, int, int, bool, float]]) -> int:
    """Write (t_s, src, dst, delivered, delay_s) rows, sorted by time (stable); returns the count.
    Times and delays are written with repr, so they read back bit for bit."""
    ordered = sorted(rows, key=lambda r: r[0])
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(COLUMNS)
        for t, src, dst, ok, delay in ordered:
            w.writerow([repr(float(t)), int(src), int(dst), int(bool(ok)), repr(float(delay))])
    return len(ordered)
