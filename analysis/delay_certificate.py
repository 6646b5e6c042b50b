"""The delay certificate: law (10) with delayed packets, as the implementation steps it, is a
linear map per control tick; its spectral radius off the formation gives the decay rate, and
the smallest delay at which it reaches 1 is the delay margin.

The model (links always up, every packet delayed by d whole control periods). Vehicle i holds
gamma_i and z_i; at the end of tick k it broadcasts the packet stamped t_{k+1} = (k+1) dt with
gamma_i(t_{k+1}) and the rate r_i(t_{k+1}) it ran at over tick k (law (10)'s gamma_dot at t_k,
``vehicle_agent.coordinator``). A packet stamped t_m is delivered before tick m + d
(``netem.relay``: d = ceil(delay_s / dt)), so at tick k every neighbour j is heard through its
packet stamped t_{k-d}, of age tau0 = d dt. The neighbour estimator
(``vehicle_agent.neighbours``) predicts gamma_j at the RK4 nodes t_k + s, s in {0, dt/2, dt},
tau = tau0 + s:

- ``hold``:            gamma_j
- ``reported_rate``:   gamma_j + r_j tau
- ``reference_rate``:  gamma_j + r_j min(tau, dt) + v_L (tau - min(tau, dt))
- ``symmetric``:       ``reference_rate`` minus (gamma_i(t_k) - gamma_i(t_{k-d}) - v_L tau0)
                       (the receiver's own departure, shared among its n neighbours, summed
                       over them)

and ``vehicle_agent.cc_law.cc_step`` advances (gamma_i, z_i) over dt by classical RK4 with
those neighbour sums at its three nodes. Everything is affine in the state, so one tick is
x_{k+1} = A x_k + b exactly (no linearisation error: law (10) and the estimators are linear;
"about the formation" only means the v_L terms fall into b). The state is what the law and the
link carry, N(2d + 3) entries::

    x_k = [z(t_k) (N),  packet stamped t_k: gamma (N), rate (N),  ...,
           packet stamped t_{k-d}: gamma (N), rate (N)]

(gamma(t_k) is the newest packet's gamma; the own history ``symmetric`` needs is the same
numbers). A uniform shift of every gamma is invariant (A s = s: the formation's direction, one
per connected graph). rho_all is the spectral radius of A off it (the quotient by s); the
coordination error theta = gamma - mean(gamma) sees only some modes (on a regular graph, such
as the ring, the modes where every vehicle does the same, the formation's common speed, are
invisible in it), and rho_coordination is the spectral radius over those it sees. While
rho_all < 1 the coordination error decays as rho_coordination^k per tick:
``decay_rate_per_s = -ln(rho_coordination) control_hz``; once rho_all >= 1 the law diverges
and the rate is -ln(rho_all) control_hz < 0 (an unseen mode growing is still coupled in by
rounding and by the PF law). For ``hold`` it is the decay towards its biased formation (the
bias is b's fixed point, ~v_L tau per neighbour). The delay margin is the smallest d, searched
over 0..``margin_search_s``, at which rho_all >= 1, in seconds d dt: every delay that rounds
up to fewer ticks converges (a delay that is not a whole number of periods arrives at the next
tick).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from analysis.graph_checks import check_graph

ESTIMATORS = ("symmetric", "reference_rate", "reported_rate", "hold")
RK4_NODES = (0.0, 0.5, 1.0)       # as vehicle_agent.cc_law.RK4_NODES (fractions of dt)
MARGIN_SEARCH_S = 10.0            # default search bound of the delay margin [s]
UNSTABLE_RHO = 1.0 - 1e-12        # rho at or above this counts as "reaches 1"


@dataclass(frozen=True)
class DelayModel:
    """Law (10) with delayed packets on a connected graph, one control tick.

    ids, edges: the graph (vehicle ids, undirected pairs); a1, a2 [-]: gains of law (10);
    estimator: one of ESTIMATORS; delay_ticks: d, whole control periods a packet takes;
    dt_s [s]: the control period; v_L [1/s]: the formation's reference rate."""

    ids: tuple[int, ...]
    edges: tuple[tuple[int, int], ...]
    a1: float
    a2: float
    estimator: str
    delay_ticks: int
    dt_s: float
    v_L: float

    @property
    def n(self) -> int:
        return len(self.ids)

    @property
    def size(self) -> int:
        """Entries of the augmented state: N (z) + 2N per packet stamped t_{k-d}..t_k."""
        return self.n * (2 * self.delay_ticks + 3)

    def gamma_index(self, slot: int) -> slice:
        """Where gamma of the packet stamped t_{k - slot} sits in the state."""
        start = self.n + 2 * self.n * slot
        return slice(start, start + self.n)

    def rate_index(self, slot: int) -> slice:
        """Where the rate [1/s] of the packet stamped t_{k - slot} sits in the state."""
        start = self.n + 2 * self.n * slot + self.n
        return slice(start, start + self.n)


@dataclass(frozen=True)
class DelayCertificate:
    """What law (10) does with packets d ticks old, linearised about the formation.

    decay_rate_per_s [1/s]: asymptotic decay rate of the coordination error, -ln(rho) hz
    (negative: the formation diverges); rho: the spectral radius it comes from,
    rho_coordination while every mode decays (rho_all < 1), else rho_all (an unstable mode the
    coordination error does not see, such as the formation's common speed on a ring, still
    takes the mission away: rounding and the PF law couple it in); rho_all, rho_coordination:
    ``TickSpectrum``;
    delay_ticks: d = ceil(delay_s hz); delay_margin_s [s]: the smallest delay d' dt at which
    rho reaches 1 (None: none up to margin_search_s); delay_margin_ticks: d' (or None);
    margin_search_s [s]: the search bound; state_size: N(2d + 3); the rest: the inputs."""

    decay_rate_per_s: float
    delay_margin_s: float | None
    rho: float
    rho_all: float
    rho_coordination: float
    delay_ticks: int
    delay_margin_ticks: int | None
    margin_search_s: float
    state_size: int
    estimator: str
    delay_s: float
    control_hz: float
    v_L: float
    a1: float
    a2: float
    ids: tuple[int, ...]
    edges: tuple[tuple[int, int], ...]

    @property
    def converges(self) -> bool:
        """Every mode off the formation's shift decays (rho_all < 1)."""
        return self.rho_all < UNSTABLE_RHO


def _positive(name: str, value: float) -> float:
    value = float(value)
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name} = {value!r}: must be a finite number > 0")
    return value


def delay_ticks_of(delay_s: float, control_hz: float) -> int:
    """Whole control periods a packet delayed by delay_s [s] takes (the relay's rounding up)."""
    delay_s = float(delay_s)
    if not (math.isfinite(delay_s) and delay_s >= 0):
        raise ValueError(f"delay = {delay_s!r}: must be a finite number >= 0 [s]")
    return max(0, math.ceil(delay_s * control_hz - 1e-9))


def delay_model(edges: Iterable[Sequence[int]] | str, a1: float, a2: float, estimator: str,
                delay_ticks: int, control_hz: float, v_L: float) -> DelayModel:
    """A checked ``DelayModel`` (ValueError / GraphError naming what is wrong)."""
    if estimator not in ESTIMATORS:
        raise ValueError(f"estimator {estimator!r}: expected one of {', '.join(ESTIMATORS)}")
    v_L = float(v_L)
    if not math.isfinite(v_L):
        raise ValueError(f"v_L = {v_L!r}: must be finite [1/s]")
    ids, graph = check_graph(edges)
    return DelayModel(ids, graph, _positive("a1", a1), _positive("a2", a2), estimator,
                      int(delay_ticks), 1.0 / _positive("control_hz", control_hz), v_L)


def step(model: DelayModel, x: np.ndarray, v_L: float | None = None) -> np.ndarray:
    """One control tick of the delayed law (10): x_{k+1} from x_k, shape (size,) or (size, B)
    (B states at once). ``v_L`` [1/s] overrides the model's (0: the homogeneous part A)."""
    v_L = model.v_L if v_L is None else float(v_L)
    x = np.asarray(x, dtype=float)
    cols = x.reshape(model.size, -1)
    n, d, dt = model.n, model.delay_ticks, model.dt_s
    index = {v: i for i, v in enumerate(model.ids)}
    adj = np.zeros((n, n))
    for i, j in model.edges:
        adj[index[i], index[j]] = adj[index[j], index[i]] = 1.0
    count = adj.sum(axis=1)[:, None]                        # |N_i,p|, every link up
    z = cols[:n]
    gamma = cols[model.gamma_index(0)]
    g_old, r_old = cols[model.gamma_index(d)], cols[model.rate_index(d)]
    tau0 = d * dt
    sums = []
    for f in RK4_NODES:
        tau = tau0 + f * dt
        if model.estimator == "hold":
            est = g_old
        elif model.estimator == "reported_rate":
            est = g_old + r_old * tau
        else:
            near = min(tau, dt)
            est = g_old + r_old * near + v_L * (tau - near)
        sums.append(adj @ est)
    if model.estimator == "symmetric":
        own = gamma - g_old - v_L * tau0                     # gamma_i(t_k) - gamma_i(t_{k-d}) - v_L tau0
        sums = [s - own * (count > 0) for s in sums]
    a1, a12, h, w = model.a1, model.a1 + model.a2, 0.5 * dt, dt / 6.0
    # classical RK4 in the order of vehicle_agent.cc_law._cc_rk4
    dis = count * gamma - sums[0]
    k1g, k1z = v_L + z - dis / a1, -a12 * z + dis
    g2, z2 = gamma + h * k1g, z + h * k1z
    dis = count * g2 - sums[1]
    k2g, k2z = v_L + z2 - dis / a1, -a12 * z2 + dis
    g3, z3 = gamma + h * k2g, z + h * k2z
    dis = count * g3 - sums[1]
    k3g, k3z = v_L + z3 - dis / a1, -a12 * z3 + dis
    g4, z4 = gamma + dt * k3g, z + dt * k3z
    dis = count * g4 - sums[2]
    k4g, k4z = v_L + z4 - dis / a1, -a12 * z4 + dis
    out = np.empty_like(cols)
    out[:n] = z + w * (k1z + 2 * k2z + 2 * k3z + k4z)
    out[model.gamma_index(0)] = gamma + w * (k1g + 2 * k2g + 2 * k3g + k4g)
    out[model.rate_index(0)] = k1g                            # the rate the new packet carries
    for slot in range(d, 0, -1):                              # older packets move one slot on
        out[model.gamma_index(slot)] = cols[model.gamma_index(slot - 1)]
        out[model.rate_index(slot)] = cols[model.rate_index(slot - 1)]
    return out.reshape(x.shape)


def tick_matrix(model: DelayModel) -> np.ndarray:
    """A (size, size): the homogeneous part of one tick (x_{k+1} = A x_k + b)."""
    return step(model, np.eye(model.size), v_L=0.0)


def formation_direction(model: DelayModel) -> np.ndarray:
    """s (size,): every gamma shifted by one, z and rates unchanged; A s = s."""
    s = np.zeros(model.size)
    for slot in range(model.delay_ticks + 1):
        s[model.gamma_index(slot)] = 1.0
    return s


def transverse_matrix(model: DelayModel, A: np.ndarray | None = None) -> np.ndarray:
    """A on the quotient by the formation direction s, (size - 1, size - 1).

    In the basis (s, e_2, ..., e_n), with e_1 the first vehicle's newest gamma (s_1 = 1),
    T^-1 A T = [[1, *], [0, A_q]] and A_q = A_{ij} - u_i A_{1j} (i, j != 1), u = s - e_1."""
    A = tick_matrix(model) if A is None else A
    s = formation_direction(model)
    first = model.gamma_index(0).start
    u = s.copy()
    u[first] = 0.0
    keep = np.delete(np.arange(model.size), first)
    return (A - np.outer(u, A[first]))[np.ix_(keep, keep)]


def spectral_radius(model: DelayModel) -> float:
    """rho of one tick off the formation [-] (every mode but the formation's shift)."""
    Aq = transverse_matrix(model)
    return float(np.max(np.abs(scipy.linalg.eigvals(Aq, check_finite=False))))


@dataclass(frozen=True)
class TickSpectrum:
    """rho_all: spectral radius of one tick off the formation's shift (every other mode,
    the formation's common speed modes included); rho_coordination: over the modes the
    coordination error theta = gamma - mean(gamma) sees (on a regular graph the modes where
    every vehicle does the same are invisible in it)."""

    rho_all: float
    rho_coordination: float


OBSERVABLE = 1e-8     # |C v| / |v| above which a mode shows in the coordination error


def tick_spectrum(model: DelayModel) -> TickSpectrum:
    """Both spectral radii of one tick, from the eigenvectors of A: the formation's shift is
    the eigenvalue 1 whose eigenvector is s (removed); a mode is seen by the coordination
    error when its eigenvector's newest gammas are not all equal (|C v| > OBSERVABLE |v|)."""
    A = tick_matrix(model)
    w, V = scipy.linalg.eig(A, check_finite=False)
    g = V[model.gamma_index(0)]
    seen = np.linalg.norm(g - g.mean(axis=0), axis=0) > OBSERVABLE * np.linalg.norm(V, axis=0)
    shift = np.flatnonzero(~seen)
    drop = shift[np.argmin(np.abs(w[shift] - 1.0))]
    rest = np.delete(np.arange(w.size), drop)
    rho_all = float(np.max(np.abs(w[rest])))
    rho_seen = float(np.max(np.abs(w[seen]))) if seen.any() else 0.0
    return TickSpectrum(rho_all, rho_seen)


def delay_polynomial(model: DelayModel) -> tuple[np.ndarray, np.ndarray]:
    """(A0, A1), each (3N, 3N), with s_k = [z, gamma, rate](t_k) (the newest packet):
    s_{k+1} = A0 s_k + A1 s_{k-d} (homogeneous part). The eigenvalues of one tick are the
    roots of det(lambda^d (lambda I - A0) - A1) (a monic polynomial of degree 3N(d + 1); the
    extra roots are zeros: z(t_{k-d}) is never read). For d = 0, A1 = 0 and A0 is the tick."""
    n3 = 3 * model.n
    d = model.delay_ticks
    old = np.r_[model.gamma_index(d), model.rate_index(d)] if d else np.array([], dtype=int)
    cols = np.r_[np.arange(n3), old]
    basis = np.zeros((model.size, cols.size))
    basis[cols, np.arange(cols.size)] = 1.0
    image = step(model, basis, v_L=0.0)[:n3]
    A0, A1 = image[:, :n3], np.zeros((n3, n3))
    if d:
        A1[:, model.n:] = image[:, n3:]
    return A0, A1


def reaches_one(model: DelayModel, max_points: int = 1 << 19) -> bool:
    """Whether rho (off the formation) is >= 1, by the argument principle: with
    f(lambda) = det(lambda^d (lambda I - A0) - A1) / (lambda - 1) (the formation's root
    divided out), every root of f lies inside the unit circle iff the winding number of f
    along it equals deg f = 3N(d + 1) - 1. The circle is sampled until no step turns the phase
    by more than pi/4 (a root near the circle needs many samples); past ``max_points`` the
    eigenvalues decide instead."""
    A0, A1 = delay_polynomial(model)
    n3, d = A0.shape[0], model.delay_ticks
    degree = n3 * (d + 1) - 1
    eye = np.eye(n3)
    points = max(256, 4 * (degree + 1))
    while points <= max_points:
        phase = np.empty(points)
        for start in range(0, points, 8192):
            theta = 2 * np.pi * (np.arange(start, min(points, start + 8192)) + 0.5) / points
            lam = np.exp(1j * theta)[:, None, None]
            sign, _ = np.linalg.slogdet(lam ** d * (lam * eye - A0) - A1)
            phase[start:start + theta.size] = np.angle(sign) - np.angle(lam[:, 0, 0] - 1.0)
        turn = np.angle(np.exp(1j * np.diff(np.r_[phase, phase[0]])))
        if np.max(np.abs(turn)) < np.pi / 4:
            return int(round(turn.sum() / (2 * np.pi))) < degree
        points *= 4
    return spectral_radius(model) >= UNSTABLE_RHO


def delay_margin_ticks(edges, a1: float, a2: float, estimator: str, control_hz: float,
                       v_L: float, max_ticks: int) -> int | None:
    """The smallest d in 0..max_ticks at which rho_all reaches 1, or None (every d converges).
    Remembered per graph, gains, estimator and rate (a sweep asks for it at every delay)."""
    _, graph = check_graph(edges)
    return _margin_ticks(graph, float(a1), float(a2), estimator, float(control_hz), float(v_L),
                         int(max_ticks))


@functools.lru_cache(maxsize=256)
def _margin_ticks(edges, a1, a2, estimator, control_hz, v_L, max_ticks) -> int | None:
    for d in range(0, max_ticks + 1):
        if reaches_one(delay_model(edges, a1, a2, estimator, d, control_hz, v_L)):
            return d
    return None


def delay_certificate(edges: Iterable[Sequence[int]] | str, a1: float, a2: float,
                      estimator: str, delay_s: float, control_hz: float, v_L: float,
                      margin_search_s: float = MARGIN_SEARCH_S) -> DelayCertificate:
    """The delay certificate of law (10) on ``edges`` (pairs of vehicle ids, or "1-2,2-3"),
    gains a1, a2, ``estimator``, packets delayed by delay_s [s] (rounded up to whole periods),
    at control_hz [Hz], reference rate v_L [1/s]; the margin searched up to margin_search_s [s].
    Raises ValueError (GraphError for the graph) naming the bad input."""
    control_hz = _positive("control_hz", control_hz)
    d = delay_ticks_of(delay_s, control_hz)
    margin_search_s = float(margin_search_s)
    if not (math.isfinite(margin_search_s) and margin_search_s >= 0):
        raise ValueError(f"margin_search_s = {margin_search_s!r}: must be a finite number >= 0")
    model = delay_model(edges, a1, a2, estimator, d, control_hz, v_L)
    spectrum = tick_spectrum(model)
    rho = (spectrum.rho_coordination if spectrum.rho_all < UNSTABLE_RHO
           else spectrum.rho_all)
    margin = delay_margin_ticks(model.edges, a1, a2, estimator, control_hz, v_L,
                                int(math.floor(margin_search_s * control_hz + 1e-9)))
    return DelayCertificate(
        decay_rate_per_s=float(-math.log(rho) * control_hz) if rho > 0 else math.inf,
        delay_margin_s=None if margin is None else margin / control_hz,
        rho=rho, rho_all=spectrum.rho_all, rho_coordination=spectrum.rho_coordination,
        delay_ticks=d, delay_margin_ticks=margin, margin_search_s=margin_search_s,
        state_size=model.size, estimator=estimator, delay_s=float(delay_s),
        control_hz=control_hz, v_L=model.v_L, a1=model.a1, a2=model.a2, ids=model.ids,
        edges=model.edges)
