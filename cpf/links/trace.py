"""Trace replay (``cpf.linktrace``): per directed edge, a packet sent at t takes the fate and
the delay of that edge's last row at or before t; lost before the first, and on an edge the
trace has no rows for."""

from __future__ import annotations

import bisect
from pathlib import Path
from typing import Literal

import numpy as np

from cpf.linktrace import EdgeTrace, read_trace
from cpf.links.model import TIME_EPS_S, LinkModel

_NO_ROWS = EdgeTrace((), (), ())


class Trace(LinkModel):
    """Replay of a link trace (CSV t_s, src, dst, delivered, delay_s). Memory: (n,) objects,
    each edge's rows (read from ``file`` when the mission starts)."""

    model: Literal["trace"] = "trace"
    file: str          # in a scenario file: relative to the file that names it

    def check_scenario(self, edges, base_dir: Path, where: str) -> None:
        read_trace(Path(base_dir) / self.file, edges, key=f"{where}.file")

    def start(self, src: np.ndarray, dst: np.ndarray) -> np.ndarray:
        rows = read_trace(self.file, key="link.file")
        memory = np.empty(len(src), dtype=object)
        memory[:] = [rows.get(e, _NO_ROWS) for e in zip(np.asarray(src).tolist(), np.asarray(dst).tolist())]
        return memory

    @staticmethod
    def _rows_at(t_s: float, memory: np.ndarray) -> list[int]:
        """Per edge, the index of the row in force at t_s (-1: none)."""
        return [bisect.bisect_right(tr.t_s, t_s + TIME_EPS_S) - 1 for tr in memory]

    def fate(self, t_s: float, u: None, memory: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        rows = self._rows_at(t_s, memory)
        return np.array([i >= 0 and tr.delivered[i] for tr, i in zip(memory, rows)], dtype=bool), memory

    def recorded_delay_s(self, t_s: float, memory: np.ndarray) -> np.ndarray:
        rows = self._rows_at(t_s, memory)
        return np.array([tr.delay_s[i] if i >= 0 else 0.0 for tr, i in zip(memory, rows)], dtype=float)

    def describe(self) -> str:
        return f"trace: replay of {self.file}"
