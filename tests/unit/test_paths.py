"""Path library: derivatives against finite differences, C1 joints, max_speed, closest point,
the paper's helix, validation, and FleetPaths against the individual paths."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cpf.paths import (
    Arc, FleetPaths, Helix, Lawnmower, Line, PathPoint, Translated,
)

PAPER = dict(radius_m=20.0, climb_m=0.05, period=400.0, phase_rad=-3 * math.pi / 4)
Z0 = (-10.0, -5.0, 0.0)


def paper_helix() -> Helix:
    return Helix(**PAPER)


def mower(turn: int = 1, **reference) -> Lawnmower:
    return Lawnmower(origin_m=(3.0, -4.0, 12.0), heading_rad=0.7, leg_length_m=60.0,
                     spacing_m=8.0, n_legs=4, turn=turn, **reference)


NORMALISED = dict(reference_leg_length_m=50.0, reference_turn_radius_m=6.0)


def rel_err(approx: np.ndarray, exact: np.ndarray) -> float:
    """Largest row-wise |approx - exact| / |exact|."""
    return float(np.max(np.linalg.norm(approx - exact, axis=-1)
                        / np.linalg.norm(exact, axis=-1)))


def central_fd(path, gamma: np.ndarray, h: float) -> tuple[np.ndarray, ...]:
    """Central differences of p, d1, d2 at gamma with step h."""
    plus, minus = path.eval(gamma + h), path.eval(gamma - h)
    return tuple((plus[k] - minus[k]) / (2 * h) for k in range(3))


def lawnmower_interior_gammas(path: Lawnmower, rng, per_segment: int = 6) -> np.ndarray:
    edges = np.concatenate([[0.0], path.joints_gamma, [path.gamma_end]])
    lo, hi = edges[:-1], edges[1:]
    t = rng.uniform(0.05, 0.95, size=(lo.size, per_segment))
    return (lo[:, None] + (hi - lo)[:, None] * t).ravel()


# (path, gammas, step) with step ~ 2e-4 x the path's length scale: truncation ~ 1e-8 relative
CURVED_CASES = {
    "helix": (paper_helix(), lambda r: r.uniform(-500, 900, 40), 2e-4 * 400 / (2 * math.pi)),
    "helix_descending": (Helix(7.0, -0.8, 50.0, 0.3, (1.0, 2.0, 3.0)),
                         lambda r: r.uniform(-100, 100, 40), 2e-4 * 50 / (2 * math.pi)),
    "arc_cw_climb": (Arc((10.0, -5.0, 2.0), 15.0, 0.4, +1, 0.1),
                     lambda r: r.uniform(-200, 200, 40), 2e-4 * 15),
    "arc_ccw": (Arc((0.0, 0.0, 0.0), 3.0, -2.0, -1), lambda r: r.uniform(-50, 50, 40), 2e-4 * 3),
    "translated_helix": (Translated(paper_helix(), (1.0, -2.0, -10.0)),
                         lambda r: r.uniform(0, 800, 40), 2e-4 * 400 / (2 * math.pi)),
    "lawnmower_stbd": (mower(+1), lambda r: lawnmower_interior_gammas(mower(+1), r), 2e-4 * 4),
    "lawnmower_port": (mower(-1), lambda r: lawnmower_interior_gammas(mower(-1), r), 2e-4 * 4),
    "translated_lawnmower": (Translated(mower(+1), (0.0, 5.0, 1.0)),
                             lambda r: lawnmower_interior_gammas(mower(+1), r), 2e-4 * 4),
    "lawnmower_normalised": (mower(-1, **NORMALISED),
                             lambda r: lawnmower_interior_gammas(mower(-1, **NORMALISED), r),
                             2e-4 * 4),
}


@pytest.mark.parametrize("name", sorted(CURVED_CASES))
def test_derivatives_match_central_differences(name):
    path, gammas, h = CURVED_CASES[name]
    gamma = gammas(np.random.default_rng(1))
    pt = path.eval(gamma)
    fd1, fd2, fd3 = central_fd(path, gamma, h)
    assert rel_err(fd1, pt.d1) < 1e-6
    if isinstance(getattr(path, "template", path), Lawnmower):
        arc = np.linalg.norm(pt.d2, axis=1) > 0      # legs: d2 = d3 = 0 exactly
        assert arc.sum() > 0 and (~arc).sum() > 0
        assert np.all(fd2[~arc] == 0) and np.all(pt.d3[~arc] == 0)
        assert rel_err(fd2[arc], pt.d2[arc]) < 1e-6
        assert rel_err(fd3[arc], pt.d3[arc]) < 1e-6
    else:
        assert rel_err(fd2, pt.d2) < 1e-6
        assert rel_err(fd3, pt.d3) < 1e-6


def test_line_derivatives_and_arc_length():
    line = Line((1.0, 2.0, 3.0), (3.0, 0.0, -4.0))
    assert line.direction == pytest.approx((0.6, 0.0, -0.8), abs=1e-15)
    gamma = np.random.default_rng(2).uniform(-100, 100, 30)
    pt = line.eval(gamma)
    fd1, fd2, _ = central_fd(line, gamma, 1e-2)
    assert rel_err(fd1, pt.d1) < 1e-9
    assert np.all(fd2 == 0) and np.all(pt.d2 == 0) and np.all(pt.d3 == 0)
    # gamma is arc length
    np.testing.assert_allclose(np.linalg.norm(pt.p - np.array([1.0, 2.0, 3.0]), axis=1),
                               np.abs(gamma), rtol=1e-12)


def test_scalar_gamma_returns_one_row():
    for path in (paper_helix(), Line((0, 0, 0), (1, 0, 0)), Arc((0, 0, 0), 2.0), mower(),
                 Translated(mower(), (1, 1, 1))):
        pt = path.eval(3.0)
        assert isinstance(pt, PathPoint)
        assert all(a.shape == (1, 3) for a in pt)


def test_paper_helix_formula():
    helix = paper_helix()
    fleet = FleetPaths(tuple(Translated(helix, (0.0, 0.0, z)) for z in Z0))
    for gamma in (0.0, 37.5, 150.0, 400.0, 1234.5):
        th = 2 * math.pi / 400 * gamma - 3 * math.pi / 4
        pt = fleet.eval(np.full(3, gamma))
        for i, z0 in enumerate(Z0):
            expected = [20 * math.cos(th), 20 * math.sin(th), 0.05 * gamma + z0]
            np.testing.assert_allclose(pt.p[i], expected, rtol=0, atol=1e-12)
    # by hand: gamma = 0 is at angle -135 deg; gamma = 150 at angle 0, 7.5 m deeper
    np.testing.assert_allclose(helix.eval(0.0).p[0], [-20 / math.sqrt(2), -20 / math.sqrt(2), 0],
                               atol=1e-12)
    np.testing.assert_allclose(helix.eval(150.0).p[0], [20.0, 0.0, 7.5], atol=1e-12)
    assert helix.max_speed() == pytest.approx(math.hypot(2 * math.pi * 20 / 400, 0.05), rel=1e-15)
    # Helix's center z is the paper's z0_i: same path as the Translated copy
    np.testing.assert_allclose(Helix(**PAPER, center_m=(0, 0, -10)).eval(77.0).p,
                               fleet.eval(np.full(3, 77.0)).p[:1], atol=1e-12)


def test_arc_turn_convention_ned():
    """turn = +1 from due West of the centre heads North (clockwise seen from above in NED)."""
    arc = Arc((0.0, 0.0, 0.0), 10.0, start_angle_rad=-math.pi / 2, turn=+1)
    pt = arc.eval(0.0)
    np.testing.assert_allclose(pt.p[0], [0.0, -10.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(pt.d1[0], [1.0, 0.0, 0.0], atol=1e-12)
    # a quarter circle later it is due North of the centre heading East
    np.testing.assert_allclose(arc.eval(5 * math.pi).p[0], [10.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(arc.eval(5 * math.pi).d1[0], [0.0, 1.0, 0.0], atol=1e-12)
    ccw = Arc((0.0, 0.0, 0.0), 10.0, start_angle_rad=-math.pi / 2, turn=-1)
    np.testing.assert_allclose(ccw.eval(0.0).d1[0], [-1.0, 0.0, 0.0], atol=1e-12)
    # periodic: a full circle is 2 pi r of gamma
    np.testing.assert_allclose(arc.eval(20 * math.pi).p, arc.eval(0.0).p, atol=1e-12)


def test_lawnmower_geometry():
    m = Lawnmower((0.0, 0.0, 5.0), 0.0, 100.0, 10.0, 3, turn=+1)
    assert m.length_m == pytest.approx(300 + 2 * math.pi * 5)
    np.testing.assert_allclose(m.joints_gamma, [100, 100 + 5 * math.pi, 200 + 5 * math.pi,
                                                200 + 10 * math.pi])
    ends = m.eval([0.0, 100.0, 100 + 2.5 * math.pi, 100 + 5 * math.pi, m.length_m])
    # North legs, stepping East (starboard of a North heading); arc apex 5 m past the leg end
    np.testing.assert_allclose(ends.p, [[0, 0, 5], [100, 0, 5], [105, 5, 5], [100, 10, 5],
                                        [100, 20, 5]], atol=1e-12)
    np.testing.assert_allclose(ends.d1[[0, 3, 4]], [[1, 0, 0], [-1, 0, 0], [1, 0, 0]], atol=1e-12)
    # port version mirrors across the first leg
    port = Lawnmower((0.0, 0.0, 5.0), 0.0, 100.0, 10.0, 3, turn=-1)
    np.testing.assert_allclose(port.eval(m.length_m).p, [[100, -20, 5]], atol=1e-12)
    # straight extension outside [0, length]
    ext = m.eval([-7.0, m.length_m + 7.0])
    np.testing.assert_allclose(ext.p, [[-7, 0, 5], [107, 20, 5]], atol=1e-12)
    assert np.all(ext.d2 == 0)
    # constant depth, unit speed everywhere
    g = np.linspace(-10, m.length_m + 10, 2001)
    pt = m.eval(g)
    assert np.all(pt.p[:, 2] == 5.0)
    np.testing.assert_allclose(np.linalg.norm(pt.d1, axis=1), 1.0, atol=1e-12)


@pytest.mark.parametrize("turn", [+1, -1])
def test_lawnmower_c1_at_joints(turn):
    m = mower(turn)
    joints = m.joints_gamma
    assert joints.size == 2 * (m.n_legs - 1)
    eps = 1e-9
    left, right = m.eval(joints - eps), m.eval(joints + eps)
    assert np.max(np.abs(left.p - right.p)) < 1e-7
    assert np.max(np.abs(left.d1 - right.d1)) < 1e-7
    # the curvature does jump there: 0 on legs, 1 / rho = 2 / spacing on arcs
    curv = np.stack([np.linalg.norm(left.d2, axis=1), np.linalg.norm(right.d2, axis=1)])
    expected = np.where(np.arange(joints.size) % 2 == 0, [[0.0], [0.25]], [[0.25], [0.0]])
    np.testing.assert_allclose(curv, expected, atol=1e-12)


def _abreast_mowers(**reference) -> list[Lawnmower]:
    """Three North-running lawnmowers side by side (East 10, 5, 0 m), legs 80 m, turn radii
    15, 20, 25 m (spacings 30, 40, 50): the first turns are concentric about (80, 25)."""
    return [Lawnmower((0.0, 10.0 - 5.0 * i, 3.0), 0.0, 80.0, 30.0 + 10.0 * i, 4, **reference)
            for i in range(3)]


def _progress(path: Lawnmower, gamma: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(segment index, fraction of the segment done) at gamma, from the geometry alone: on a
    leg the along-heading distance from its start, in a turn the angle turned over pi."""
    edges = np.concatenate([[0.0], path.joints_gamma, [path.gamma_end]])
    seg = np.clip(np.searchsorted(edges, gamma, side="right") - 1, 0, edges.size - 2)
    p = path.eval(gamma).p
    frac = np.empty(gamma.size)
    for n, (j, pn) in enumerate(zip(seg, p)):
        start = path.eval(edges[j]).p[0]
        if j % 2 == 0:                                   # leg: distance along it
            frac[n] = np.linalg.norm(pn - start) / path.leg_length_m
        else:                                            # turn: chord angle from its start
            half_chord = np.linalg.norm(pn - start) / path.spacing_m    # chord / (2 rho)
            frac[n] = 2 * np.arcsin(min(1.0, half_chord)) / math.pi
    return seg, frac


def test_normalised_lawnmowers_stay_abreast_and_plain_ones_shear():
    """Shared reference (legs 80 m, turns of 20 m): for every gamma all three are in the same
    segment at the same fraction of it. Plain arc length: after the first turn the one with the
    25 m turns is pi (25 - 15) = 31 m behind the one with 15 m turns."""
    gamma = np.linspace(0.0, 3 * 80.0 + 3 * math.pi * 20.0 - 1e-6, 1201)
    normalised = _abreast_mowers(reference_leg_length_m=80.0, reference_turn_radius_m=20.0)
    segs, fracs = zip(*(_progress(m, gamma) for m in normalised))
    for k in (1, 2):
        np.testing.assert_array_equal(segs[k], segs[0])
        np.testing.assert_allclose(fracs[k], fracs[0], atol=1e-9)
    # on the first leg and in the first (concentric) turn they are on one radial line
    p = np.stack([m.eval(gamma).p for m in normalised])
    first = gamma < 80.0 + math.pi * 20.0
    bearing = np.arctan2(p[:, first, 1] - 25.0, p[:, first, 0] - 80.0)
    in_turn = gamma[first] > 80.0
    np.testing.assert_allclose(bearing[:, in_turn] - bearing[1, in_turn], 0.0, atol=1e-9)

    plain = _abreast_mowers()
    g_leg1 = 80.0 + math.pi * 25.0 + 10.0        # 10 m into leg 1 of the widest-turn one
    p_plain = np.array([m.eval(g_leg1).p[0] for m in plain])
    assert p_plain[0, 0] - p_plain[2, 0] == pytest.approx(-math.pi * 10.0, abs=1e-9)  # southbound
    p_norm = np.array([m.eval(80.0 + math.pi * 20.0 + 10.0).p[0] for m in normalised])
    np.testing.assert_allclose(p_norm[:, 0], p_norm[0, 0], atol=1e-9)


def test_normalised_lawnmower_speeds_and_bounds():
    m = mower(+1, **NORMALISED)                        # own legs 60 m, own turns 4 m
    assert m.length_m == pytest.approx(4 * 60.0 + 3 * math.pi * 4.0)
    assert m.gamma_end == pytest.approx(4 * 50.0 + 3 * math.pi * 6.0)
    np.testing.assert_allclose(m.joints_gamma[:2], [50.0, 50.0 + 6.0 * math.pi])
    g = np.linspace(-5.0, m.gamma_end + 5.0, 4001)
    speed = np.linalg.norm(m.eval(g).d1, axis=1)
    legs = np.isclose(speed, 60.0 / 50.0, atol=1e-12)
    turns = np.isclose(speed, 4.0 / 6.0, atol=1e-12)
    assert np.all(legs | turns) and turns.any()
    assert m.max_speed() == pytest.approx(1.2)
    np.testing.assert_allclose(m.eval(m.gamma_end).p, mower(+1).eval(mower(+1).length_m).p,
                               atol=1e-9)              # same curve, reparametrised
    with pytest.raises(ValueError, match="reference_turn_radius_m must be positive"):
        mower(+1, reference_turn_radius_m=0.0)


MAX_SPEED_CASES = [
    (paper_helix(), (-400, 400)),
    (Helix(7.0, -0.8, 50.0, 0.3), (-60, 60)),
    (Line((0, 0, 0), (1, 2, 2)), (-10, 10)),
    (Arc((0, 0, 0), 4.0, 0.0, -1, 0.3), (-40, 40)),
    (mower(), (-10, 250)),
    (Translated(Arc((1, 2, 3), 4.0, climb_per_m=-0.2), (5, 5, 5)), (-40, 40)),
]


@pytest.mark.parametrize("path,window", MAX_SPEED_CASES)
def test_max_speed_against_dense_difference_quotients(path, window):
    g = np.linspace(*window, 200_001)
    p = path.eval(g).p
    speed = np.linalg.norm(np.diff(p, axis=0), axis=1) / np.diff(g)
    assert path.max_speed() == pytest.approx(speed.max(), rel=1e-6)


def perpendicular_points(path, gamma0, rng, max_offset):
    """p_d(gamma0) + offset orthogonal to d1, |offset| <= max_offset."""
    pt = path.eval(gamma0)
    t = pt.d1 / np.linalg.norm(pt.d1, axis=1, keepdims=True)
    v = rng.normal(size=pt.p.shape)
    v -= np.sum(v * t, axis=1, keepdims=True) * t
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    return pt.p + v * rng.uniform(0.1, max_offset, (len(gamma0), 1))


CLOSEST_CASES = {
    # path, gamma0 sampler, half window, max perpendicular offset (< radius of curvature)
    "helix": (paper_helix(), lambda r: r.uniform(-400, 800, 50), 30.0, 10.0),
    "translated_helix": (Translated(paper_helix(), (0, 0, -5)), lambda r: r.uniform(0, 400, 50),
                         30.0, 10.0),
    "line": (Line((1, 2, 3), (1, 1, 0)), lambda r: r.uniform(-50, 50, 50), 10.0, 20.0),
    "arc": (Arc((0, 0, 0), 12.0, 1.0, -1, 0.05), lambda r: r.uniform(-30, 30, 50), 8.0, 5.0),
    "lawnmower": (mower(), lambda r: lawnmower_interior_gammas(mower(), r, 8), 3.0, 3.5),
}


@pytest.mark.parametrize("name", sorted(CLOSEST_CASES))
def test_closest_gamma_recovers_perpendicular_offsets(name):
    path, sampler, half, offset = CLOSEST_CASES[name]
    rng = np.random.default_rng(3)
    gamma0 = sampler(rng)
    p = perpendicular_points(path, gamma0, rng, offset)
    shift = rng.uniform(-0.8, 0.8, gamma0.size) * half       # gamma0 anywhere in the window
    got = path.closest_gamma(p, gamma0 + shift - half, gamma0 + shift + half, grid=16)
    np.testing.assert_allclose(got, gamma0, rtol=0, atol=1e-9 * max(1.0, np.abs(gamma0).max()))


@pytest.mark.parametrize("name", sorted(CLOSEST_CASES))
def test_closest_gamma_agrees_with_brute_force(name):
    path, sampler, half, offset = CLOSEST_CASES[name]
    rng = np.random.default_rng(4)
    gamma0 = sampler(rng)[:12]
    p = path.eval(gamma0).p + rng.normal(scale=offset / 2, size=(gamma0.size, 3))
    lo, hi = gamma0 - 2 * half, gamma0 + half                 # (K,) windows
    got = path.closest_gamma(p, lo, hi)
    d_got = np.linalg.norm(path.eval(got).p - p, axis=1)
    for k in range(gamma0.size):
        g = np.linspace(lo[k], hi[k], 200_001)
        d = np.linalg.norm(path.eval(g).p - p[k], axis=1)
        i = int(np.argmin(d))
        assert d_got[k] <= d[i] + 1e-12
        assert abs(got[k] - g[i]) <= 2 * (g[1] - g[0])
        assert lo[k] <= got[k] <= hi[k]


def test_closest_gamma_clamps_to_window_and_accepts_scalars():
    line = Line((0, 0, 0), (1, 0, 0))
    got = line.closest_gamma(np.array([[50.0, 3.0, 0.0], [-50.0, 0.0, 1.0], [2.5, 1.0, 1.0]]),
                             0.0, 10.0)
    np.testing.assert_allclose(got, [10.0, 0.0, 2.5], atol=1e-12)
    assert line.closest_gamma(np.array([4.0, 1.0, 0.0]), 0.0, 10.0).shape == (1,)
    with pytest.raises(ValueError):
        line.closest_gamma(np.zeros((1, 3)), 1.0, 0.0)


def test_closest_gamma_picks_the_right_turn_of_the_helix():
    """Over a whole turn the distance to a helix has several local minima; the grid must pick
    the global one (checked against brute force for points near the axis)."""
    helix = paper_helix()
    rng = np.random.default_rng(5)
    p = np.column_stack([rng.uniform(-8, 8, 10), rng.uniform(-8, 8, 10), rng.uniform(-5, 25, 10)])
    got = helix.closest_gamma(p, 0.0, 400.0, grid=400)
    g = np.linspace(0, 400, 400_001)
    pd = helix.eval(g).p
    for k in range(10):
        d = np.linalg.norm(pd - p[k], axis=1)
        assert np.linalg.norm(helix.eval(got[k]).p - p[k]) <= d.min() + 1e-12


def test_paper_initial_gammas():
    """Vehicle 1 of the paper starts 8.88 m from its helix at gamma ~ 80.4 (controller.md)."""
    fleet = FleetPaths(tuple(Translated(paper_helix(), (0, 0, z)) for z in Z0))
    p0 = np.array([[5.0, -10.0, -5.0], [5.0, -15.0, 0.0], [5.0, -20.0, 5.0]])
    gamma = fleet.closest_gamma(p0, 0.0, 400.0, grid=400)
    pt = fleet.eval(gamma)
    np.testing.assert_allclose(np.sum((p0 - pt.p) * pt.d1, axis=1), 0.0, atol=1e-9)
    assert gamma[0] == pytest.approx(80.4, abs=0.05)
    assert np.linalg.norm(p0[0] - pt.p[0]) == pytest.approx(8.88, abs=0.01)


def mixed_fleet() -> tuple:
    helix = paper_helix()
    m = mower()
    return (
        Translated(helix, (0, 0, -10)), Translated(helix, (0, 0, -5)), helix,
        Line((1, 2, 3), (0, 1, 1)), m, Translated(m, (0, 10, 0)),
        Translated(Translated(m, (1, 0, 0)), (0, 0, 2)), Arc((5, 5, 5), 9.0, 0.5, -1, 0.02),
        Helix(5.0, -0.2, 60.0, 1.0, (3, 3, 3)), Translated(Arc((0, 0, 0), 4.0), (1, 1, 1)),
    )


def test_fleet_rows_equal_individual_paths():
    paths = mixed_fleet()
    fleet = FleetPaths(paths)
    assert fleet.n == len(paths)
    assert fleet.n_groups == 4          # Helix, Line, Arc stacked per type; one Lawnmower value
    rng = np.random.default_rng(6)
    gamma = rng.uniform(5, 200, len(paths))
    pt = fleet.eval(gamma)
    for i, path in enumerate(paths):
        single = path.eval(gamma[i])
        for k in range(4):
            np.testing.assert_allclose(pt[k][i], single[k][0], rtol=1e-13, atol=1e-12)
    np.testing.assert_array_equal(fleet.max_speed(), [p.max_speed() for p in paths])
    # translated copies of one helix make a single group
    assert FleetPaths(tuple(Translated(paper_helix(), (0, 0, z)) for z in Z0)).n_groups == 1


def test_fleet_derivatives_match_central_differences():
    fleet = FleetPaths(mixed_fleet())
    rng = np.random.default_rng(7)
    # gammas well inside the first leg or arc of the lawnmowers (joints at 60, 60 + 4 pi, ...)
    gamma = rng.uniform(10, 50, fleet.n)
    gamma[4] = 60 + 2 * math.pi                 # middle of an arc
    h = 1e-3
    pt = fleet.eval(gamma)
    plus, minus = fleet.eval(gamma + h), fleet.eval(gamma - h)
    fd = [(plus[k] - minus[k]) / (2 * h) for k in range(3)]
    assert rel_err(fd[0], pt.d1) < 1e-6
    curved = np.linalg.norm(pt.d2, axis=1) > 0
    assert curved.sum() == 7                   # 3 helices, arc of lawnmower, 2 arcs, helix
    assert np.all(fd[1][~curved] == 0)
    assert rel_err(fd[1][curved], pt.d2[curved]) < 1e-6
    assert rel_err(fd[2][curved], pt.d3[curved]) < 1e-6


def test_fleet_closest_gamma_matches_individual_paths():
    paths = mixed_fleet()
    fleet = FleetPaths(paths)
    rng = np.random.default_rng(8)
    gamma0 = rng.uniform(10, 50, fleet.n)
    p = fleet.eval(gamma0).p + rng.normal(scale=0.5, size=(fleet.n, 3))
    lo, hi = gamma0 - 5, gamma0 + 5
    got = fleet.closest_gamma(p, lo, hi)
    want = np.concatenate([path.closest_gamma(p[i], lo[i], hi[i]) for i, path in enumerate(paths)])
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
    with pytest.raises(ValueError):
        fleet.eval(np.zeros(fleet.n + 1))


@pytest.mark.parametrize("make,field", [
    (lambda: Helix(0.0, 0.05, 400, 0), "radius_m"),
    (lambda: Helix(-20, 0.05, 400, 0), "radius_m"),
    (lambda: Helix(20, 0.05, 0.0, 0), "period"),
    (lambda: Helix(20, float("nan"), 400, 0), "climb_m"),
    (lambda: Helix(20, 0.05, 400, 0, (0, 0)), "center_m"),
    (lambda: Line((0, 0, 0), (0, 0, 0)), "direction"),
    (lambda: Line((0, 0), (1, 0, 0)), "start_m"),
    (lambda: Arc((0, 0, 0), 0.0), "radius_m"),
    (lambda: Arc((0, 0, 0), 1.0, turn=0), "turn"),
    (lambda: Arc((0, 0, 0), 1.0, turn=2), "turn"),
    (lambda: Lawnmower((0, 0, 0), 0.0, 0.0, 10, 3), "leg_length_m"),
    (lambda: Lawnmower((0, 0, 0), 0.0, 100, -1.0, 3), "spacing_m"),
    (lambda: Lawnmower((0, 0, 0), 0.0, 100, 10, 0), "n_legs"),
    (lambda: Lawnmower((0, 0, 0), 0.0, 100, 10, 2.5), "n_legs"),
    (lambda: Lawnmower((0, 0, 0), 0.0, 100, 10, 3, turn=0), "turn"),
    (lambda: Translated(paper_helix(), (0, 0)), "offset_m"),
])
def test_bad_parameters_rejected(make, field):
    with pytest.raises(ValueError, match=field):
        make()


def test_fleet_rejects_empty_and_non_paths():
    with pytest.raises(ValueError, match="paths"):
        FleetPaths(())
    with pytest.raises(TypeError):
        FleetPaths((paper_helix(), "helix"))


def test_arcs_with_a_reference_radius_turn_together_and_keep_their_derivatives():
    """Concentric arcs normalised to one reference radius: same gamma, same angle (no shear);
    analytic derivatives agree with finite differences."""
    from cpf.paths import Arc

    inner = Arc((0.0, 0.0, 0.0), 20.0, 0.3, 1, 0.01, reference_radius_m=25.0)
    outer = Arc((0.0, 0.0, 0.0), 30.0, 0.3, 1, 0.01, reference_radius_m=25.0)
    gamma = np.linspace(-40.0, 90.0, 27)
    ang = lambda pt: np.arctan2(pt.p[:, 1], pt.p[:, 0])
    assert np.allclose(ang(inner.eval(gamma)), ang(outer.eval(gamma)), atol=1e-12)
    assert np.allclose(ang(inner.eval(gamma)), np.angle(np.exp(1j * (0.3 + gamma / 25.0))), atol=1e-12)
    for arc in (inner, outer):
        h = 1e-4
        d = [arc.eval(gamma + h), arc.eval(gamma - h), arc.eval(gamma)]
        assert np.allclose((d[0].p - d[1].p) / (2 * h), d[2].d1, atol=1e-6)
        assert np.allclose((d[0].d1 - d[1].d1) / (2 * h), d[2].d2, atol=1e-6)
        assert np.allclose((d[0].d2 - d[1].d2) / (2 * h), d[2].d3, atol=1e-6)
        assert np.allclose(np.linalg.norm(d[2].d1, axis=1), arc.max_speed())
    plain = Arc((0.0, 0.0, 0.0), 20.0, 0.3, 1, 0.01)
    assert np.allclose(plain.eval(gamma).p, Arc((0.0, 0.0, 0.0), 20.0, 0.3, 1, 0.01, reference_radius_m=20.0).eval(gamma).p)
