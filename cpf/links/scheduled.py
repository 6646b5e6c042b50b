"""Time-scheduled link models: the edge state is a deterministic function of time t [s]; a
packet sent at t is delivered if the edge is up at t, and nothing is drawn."""

from __future__ import annotations

import math
from typing import ClassVar, Literal

import numpy as np
from pydantic import Field, field_validator, model_validator

from cpf.graph import Edge, normalize_edges
from cpf.links.model import TIME_EPS_S, LinkModel, Strict


class AlwaysUp(LinkModel):
    """Every packet is delivered."""

    model: Literal["always"] = "always"
    scheduled: ClassVar[bool] = True

    def is_up(self, t_s: float, memory: np.ndarray) -> np.ndarray:
        return np.ones(len(memory), dtype=bool)

    def describe(self) -> str:
        return "always up"


class Periodic(LinkModel):
    """Edge down during [phase_s + k period_s, phase_s + k period_s + down_fraction period_s).

    With phase_s = 0 the first outage starts at t = 0. The paper (section V.B): period_s = 10,
    down_fraction = 0.75, i.e. alpha = 0.75, T0 = 7.5 s when every edge follows it.
    """

    model: Literal["periodic"] = "periodic"
    period_s: float = Field(gt=0)              # [s]
    down_fraction: float = Field(ge=0, le=1)   # of every period [-]
    phase_s: float = 0.0                       # start of the first outage [s]
    scheduled: ClassVar[bool] = True

    def is_up(self, t_s: float, memory: np.ndarray) -> np.ndarray:
        cycle = ((t_s - self.phase_s) + TIME_EPS_S) / self.period_s
        frac = cycle - math.floor(cycle)
        return np.full(len(memory), not frac < self.down_fraction)

    def describe(self) -> str:
        return (
            f"periodic: down {self.down_fraction:.0%} of every {self.period_s:g} s"
            f" (phase {self.phase_s:g} s)"
        )


class Window(Strict):
    """Undirected edges (vehicle ids) cut during [start_s, end_s); no edges: every edge."""

    start_s: float = Field(ge=0)     # [s]
    end_s: float                     # [s]
    edges: tuple[Edge, ...] = ()     # each (i, j) with i < j, sorted; empty: every edge

    @field_validator("edges")
    @classmethod
    def _undirected(cls, edges: tuple[Edge, ...]) -> tuple[Edge, ...]:
        return normalize_edges(edges)

    @model_validator(mode="after")
    def _ordered(self) -> "Window":
        if not self.end_s > self.start_s:
            raise ValueError(f"end_s ({self.end_s}) must be after start_s ({self.start_s})")
        return self

    def active(self, t_s: float) -> bool:
        """Is t_s [s] inside the window (within TIME_EPS_S before its start counts)?"""
        return self.start_s <= t_s + TIME_EPS_S < self.end_s


class Scripted(LinkModel):
    """Edges cut during scripted windows, up otherwise. Memory: (n, windows) bool, whether
    window w cuts edge n when it is active."""

    model: Literal["scripted"] = "scripted"
    windows: tuple[Window, ...]
    scheduled: ClassVar[bool] = True

    def start(self, src: np.ndarray, dst: np.ndarray) -> np.ndarray:
        undirected = [(min(s, d), max(s, d)) for s, d in zip(np.asarray(src).tolist(), np.asarray(dst).tolist())]
        return np.array([[not w.edges or e in w.edges for w in self.windows] for e in undirected],
                        dtype=bool).reshape(len(undirected), len(self.windows))

    def is_up(self, t_s: float, memory: np.ndarray) -> np.ndarray:
        active = np.array([w.active(t_s) for w in self.windows], dtype=bool)
        return ~(memory & active).any(axis=1)

    def describe(self) -> str:
        parts = []
        for w in self.windows:
            which = ",".join(f"{i}-{j}" for i, j in w.edges) if w.edges else "all"
            parts.append(f"[{w.start_s:g}, {w.end_s:g}) s cut {which}")
        return "scripted: " + ("; ".join(parts) if parts else "no windows")
