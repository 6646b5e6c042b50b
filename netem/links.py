"""Acoustic link models: is a packet sent on the directed edge src -> dst at time t delivered?

Two families:

- time-scheduled (``AlwaysUp``, ``Periodic``, ``Scripted``): the edge state is a deterministic
  function of time t [s]; ``is_up(t)`` returns it and ``transmit(t) == is_up(t)``.
- packet-random (``Bernoulli``, ``GilbertElliott``): each ``transmit`` call draws exactly one
  uniform from the edge's own generator; ``is_up`` returns None.

Replay contract (shared by the in-process simulation and the multi-process netem): the channel
of directed edge src -> dst owns ``np.random.default_rng(np.random.SeedSequence([seed, src,
dst]))`` and advances it only when a packet is sent on that edge. Same seed, same edge, same
sequence of ``transmit`` calls => same outcomes, whatever happens on other edges.

Spec field names are the YAML keys of the scenario file; ``LINK_MODELS`` maps the model name to
its spec class. Bad values raise ``cpf.errors.ConfigError`` (a ValueError) naming the field.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from cpf.errors import ConfigError
from cpf.graph import Edge, normalize_edges

#: Time resolution [s] of the time-scheduled models: an instant within this much *before* a
#: switching boundary counts as after it, so grid times like 200 * 0.1 = 19.999999999999996
#: land on the intended side of the boundary at t = 20.
TIME_EPS_S = 1e-9


def _check_probability(name: str, value: float) -> float:
    value = float(value)
    if not (math.isfinite(value) and 0.0 <= value <= 1.0):
        raise ConfigError(f"{name} = {value!r}: must be a probability in [0, 1]")
    return value


def _check_finite(name: str, value: float) -> float:
    value = float(value)
    if not math.isfinite(value):
        raise ConfigError(f"{name} = {value!r}: must be a finite number")
    return value


def _set(obj: object, name: str, value: object) -> None:
    object.__setattr__(obj, name, value)


# ---------------------------------------------------------------------------------------------
# Specs (frozen, validated on construction)
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class AlwaysUp:
    """Every packet is delivered."""

    def describe(self) -> str:
        return "always up"


@dataclass(frozen=True)
class Periodic:
    """Edge down during [phase_s + k period_s, phase_s + k period_s + down_fraction period_s).

    With phase_s = 0 the first outage starts at t = 0. The paper (section V.B): period_s = 10,
    down_fraction = 0.75, i.e. alpha = 0.75, T0 = 7.5 s when every edge follows it.
    """

    period_s: float
    down_fraction: float
    phase_s: float = 0.0

    def __post_init__(self) -> None:
        period_s = _check_finite("period_s", self.period_s)
        if period_s <= 0.0:
            raise ConfigError(f"period_s = {period_s!r}: must be > 0")
        _set(self, "period_s", period_s)
        _set(self, "down_fraction", _check_probability("down_fraction", self.down_fraction))
        _set(self, "phase_s", _check_finite("phase_s", self.phase_s))

    def is_up(self, t_s: float) -> bool:
        cycle = ((t_s - self.phase_s) + TIME_EPS_S) / self.period_s
        frac = cycle - math.floor(cycle)
        return not frac < self.down_fraction

    def describe(self) -> str:
        return (
            f"periodic: down {self.down_fraction:.0%} of every {self.period_s:g} s"
            f" (phase {self.phase_s:g} s)"
        )


@dataclass(frozen=True)
class Bernoulli:
    """Each packet lost independently with probability loss_prob."""

    loss_prob: float

    def __post_init__(self) -> None:
        _set(self, "loss_prob", _check_probability("loss_prob", self.loss_prob))

    def describe(self) -> str:
        return f"bernoulli: loss {self.loss_prob:g} per packet"


@dataclass(frozen=True)
class GilbertElliott:
    """Per-packet two-state Markov chain (good/bad), starting in the good state.

    Packet k is lost with probability loss_good or loss_bad according to the state s_k; then the
    state moves good -> bad with p_good_to_bad, bad -> good with p_bad_to_good. Stationary loss
    rate: pi_bad loss_bad + pi_good loss_good, pi_bad = p_gb / (p_gb + p_bg); with the default
    losses the mean burst of consecutive losses is 1 / p_bad_to_good packets.
    """

    p_good_to_bad: float
    p_bad_to_good: float
    loss_good: float = 0.0
    loss_bad: float = 1.0

    def __post_init__(self) -> None:
        for name in ("p_good_to_bad", "p_bad_to_good", "loss_good", "loss_bad"):
            _set(self, name, _check_probability(name, getattr(self, name)))

    @property
    def pi_bad(self) -> float:
        """Stationary probability of the bad state (0 if the chain never leaves good)."""
        total = self.p_good_to_bad + self.p_bad_to_good
        return self.p_good_to_bad / total if total > 0.0 else 0.0

    @property
    def stationary_loss(self) -> float:
        """Long-run fraction of packets lost."""
        return self.pi_bad * self.loss_bad + (1.0 - self.pi_bad) * self.loss_good

    def describe(self) -> str:
        return (
            f"gilbert-elliott: p_gb {self.p_good_to_bad:g}, p_bg {self.p_bad_to_good:g},"
            f" loss good/bad {self.loss_good:g}/{self.loss_bad:g}"
            f" (stationary loss {self.stationary_loss:.3g})"
        )


@dataclass(frozen=True)
class Window:
    """Undirected edges (vehicle ids) cut during [start_s, end_s); empty edges = every edge."""

    start_s: float
    end_s: float
    edges: tuple[Edge, ...] = ()

    def __post_init__(self) -> None:
        start_s = _check_finite("start_s", self.start_s)
        end_s = _check_finite("end_s", self.end_s)
        if not end_s > start_s:
            raise ConfigError(f"end_s = {end_s!r}: must be > start_s = {start_s!r}")
        _set(self, "start_s", start_s)
        _set(self, "end_s", end_s)
        _set(self, "edges", normalize_edges(self.edges))

    def cuts(self, edge: Edge, t_s: float) -> bool:
        """True if this window cuts the undirected ``edge`` at time t_s."""
        t_eff = t_s + TIME_EPS_S
        in_time = self.start_s <= t_eff < self.end_s
        return in_time and (not self.edges or edge in self.edges)


@dataclass(frozen=True)
class Scripted:
    """Edges cut during scripted windows, up otherwise."""

    windows: tuple[Window, ...]

    def __post_init__(self) -> None:
        windows = tuple(w if isinstance(w, Window) else Window(**w) for w in self.windows)
        _set(self, "windows", windows)

    def is_up(self, edge: Edge, t_s: float) -> bool:
        return not any(w.cuts(edge, t_s) for w in self.windows)

    def describe(self) -> str:
        parts = []
        for w in self.windows:
            which = ",".join(f"{i}-{j}" for i, j in w.edges) if w.edges else "all"
            parts.append(f"[{w.start_s:g}, {w.end_s:g}) s cut {which}")
        return "scripted: " + ("; ".join(parts) if parts else "no windows")


@dataclass(frozen=True)
class Trace:
    """Replay of a link trace (``cpf.linktrace``): per directed edge, a packet sent at t takes
    the fate and the delay of that edge's last row at or before t; lost before the first."""

    edges: Mapping[tuple[int, int], object]        # (src, dst) -> cpf.linktrace.EdgeTrace
    source: str = ""

    def row(self, src: int, dst: int, t_s: float) -> tuple[bool, float] | None:
        """(delivered, delay [s]) of the row in force at t_s, None if there is none."""
        tr = self.edges.get((src, dst))
        if tr is None:
            return None
        i = bisect.bisect_right(tr.t_s, t_s + TIME_EPS_S) - 1
        return None if i < 0 else (tr.delivered[i], tr.delay_s[i])

    def describe(self) -> str:
        n = sum(len(t.t_s) for t in self.edges.values())
        return f"trace: {n} rows on {len(self.edges)} directed edges ({self.source})"


LinkSpec = AlwaysUp | Periodic | Bernoulli | GilbertElliott | Scripted | Trace

#: Model name (the scenario file's ``model`` key) -> spec class.
LINK_MODELS: dict[str, type] = {
    "always_up": AlwaysUp,
    "periodic": Periodic,
    "bernoulli": Bernoulli,
    "gilbert_elliott": GilbertElliott,
    "scripted": Scripted,
    "trace": Trace,
}

TIME_SCHEDULED = (AlwaysUp, Periodic, Scripted)


# ---------------------------------------------------------------------------------------------
# Channels: one per directed edge
# ---------------------------------------------------------------------------------------------


def edge_rng(seed: int, src: int, dst: int) -> np.random.Generator:
    """The generator of directed edge src -> dst (the replay contract)."""
    for name, value in (("seed", seed), ("src", src), ("dst", dst)):
        if int(value) != value or value < 0:
            raise ConfigError(f"{name} = {value!r}: must be a non-negative integer")
    return np.random.default_rng(np.random.SeedSequence([int(seed), int(src), int(dst)]))


@dataclass
class EdgeChannel:
    """The link src -> dst under ``spec``. Stateful only for GilbertElliott (``bad``) and the
    generator; both advance once per ``transmit`` call and never with time alone."""

    spec: LinkSpec
    src: int
    dst: int
    rng: np.random.Generator
    bad: bool = False
    n_sent: int = 0
    n_lost: int = 0
    edge: Edge = field(init=False)

    def __post_init__(self) -> None:
        self.edge = (min(self.src, self.dst), max(self.src, self.dst))

    def is_up(self, t_s: float) -> bool | None:
        """Deterministic edge state at t_s for time-scheduled models; None for random ones."""
        spec = self.spec
        if isinstance(spec, AlwaysUp):
            return True
        if isinstance(spec, Periodic):
            return spec.is_up(t_s)
        if isinstance(spec, Scripted):
            return spec.is_up(self.edge, t_s)
        return None

    def transmit(self, t_s: float) -> bool:
        """Send one packet at t_s; True if it is delivered."""
        spec = self.spec
        if isinstance(spec, Bernoulli):
            delivered = bool(self.rng.random() >= spec.loss_prob)
        elif isinstance(spec, GilbertElliott):
            delivered = self._transmit_gilbert_elliott(spec)
        elif isinstance(spec, Trace):
            row = spec.row(self.src, self.dst, t_s)
            delivered = bool(row and row[0])
        else:
            delivered = bool(self.is_up(t_s))
        self.n_sent += 1
        self.n_lost += not delivered
        return delivered

    def trace_delay_s(self, t_s: float) -> float | None:
        """Trace replay: the recorded delay [s] of a packet sent at t_s (None otherwise)."""
        if isinstance(self.spec, Trace):
            row = self.spec.row(self.src, self.dst, t_s)
            return row[1] if row else 0.0
        return None

    def _transmit_gilbert_elliott(self, spec: GilbertElliott) -> bool:
        # One uniform u per packet. Split it: the loss decision is u < loss; the residual,
        # rescaled to [0, 1), is uniform and independent of that decision and drives the state
        # transition. (With the default losses 0/1 the residual is u itself.)
        u = float(self.rng.random())
        loss = spec.loss_bad if self.bad else spec.loss_good
        lost = u < loss
        residual = u / loss if lost else (u - loss) / (1.0 - loss)
        if self.bad:
            self.bad = not residual < spec.p_bad_to_good
        else:
            self.bad = residual < spec.p_good_to_bad
        return not lost


def make_channel(spec: LinkSpec, seed: int, src: int, dst: int) -> EdgeChannel:
    """The channel of directed edge src -> dst, seeded from (seed, src, dst)."""
    if not isinstance(spec, tuple(LINK_MODELS.values())):
        raise ConfigError(f"link spec {spec!r}: not one of {sorted(LINK_MODELS)}")
    if src == dst:
        raise ConfigError(f"edge {src}-{dst}: a vehicle cannot link to itself")
    return EdgeChannel(spec=spec, src=int(src), dst=int(dst), rng=edge_rng(seed, src, dst))


@dataclass(frozen=True)
class LinkPlan:
    """Link model of every edge: ``default_spec`` unless the undirected edge is overridden."""

    default_spec: LinkSpec
    overrides: Mapping[Edge, LinkSpec] = field(default_factory=dict)
    seed: int = 0
    #: the physical channel (``cpf.acoustics.ChannelParams``) every packet must also survive;
    #: None: no physical channel
    physical: object | None = None
    #: medium access (``netem.mac.MacParams``); None: ``none``
    mac: object | None = None

    def __post_init__(self) -> None:
        normalized: dict[Edge, LinkSpec] = {}
        for edge, spec in dict(self.overrides).items():
            (key,) = normalize_edges([edge])
            if key in normalized:
                raise ConfigError(f"overrides: edge {key[0]}-{key[1]} given twice")
            normalized[key] = spec
        _set(self, "overrides", normalized)
        edge_rng(self.seed, 0, 0)  # validates the seed

    def spec_for(self, src: int, dst: int) -> LinkSpec:
        return self.overrides.get((min(src, dst), max(src, dst)), self.default_spec)

    def channel(self, src: int, dst: int) -> EdgeChannel:
        """A fresh channel for directed edge src -> dst."""
        return make_channel(self.spec_for(src, dst), self.seed, src, dst)

    def scheduled_edge_up(self, edges: Sequence[Edge], t_s: np.ndarray) -> np.ndarray:
        """edge_up (K, E) bool of time-scheduled links at times t_s (K,); an undirected edge is
        up when both directions are. Raises ConfigError if an edge's model is packet-random."""
        t_s = np.asarray(t_s, dtype=float)
        out = np.empty((t_s.size, len(edges)), dtype=bool)
        for e, (i, j) in enumerate(edges):
            forward, backward = self.channel(i, j), self.channel(j, i)
            if not isinstance(forward.spec, TIME_SCHEDULED):
                raise ConfigError(
                    f"edge {i}-{j}: {type(forward.spec).__name__} is packet-random;"
                    " it has no scheduled state"
                )
            out[:, e] = [bool(forward.is_up(t) and backward.is_up(t)) for t in t_s]
        return out

    def describe(self) -> str:
        lines = [f"links (seed {self.seed}): {self.default_spec.describe()}"]
        for (i, j), spec in sorted(self.overrides.items()):
            lines.append(f"  edge {i}-{j}: {spec.describe()}")
        for extra in (self.physical, self.mac):
            if extra is not None and getattr(extra, "active", True):   # 'mac: none' says nothing
                lines.append(f"  {extra.describe()}")
        return "\n".join(lines)
