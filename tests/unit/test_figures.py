"""Fig. 1 and Fig. 2 of a synthetic mission: files, pixel sizes, and what is drawn."""

from __future__ import annotations

import struct
import sys

import numpy as np
import pytest

from ground_station.figures import (
    DPI,
    ERRORS_SIZE_IN,
    FORMATION_GID,
    LINKS_DOWN_GID,
    TRAJECTORIES_SIZE_IN,
    errors_figure,
    formation_indices,
    plot_errors,
    plot_trajectories,
    trajectories_figure,
)
from analysis.outages import outage_intervals
from tests.unit.test_metrics import DT, make_series


@pytest.fixture(scope="module")
def series():
    return make_series()


def png_size(path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    assert data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


def test_errors_png_size(series, tmp_path):
    out = plot_errors(series, tmp_path / "fig2.png")
    assert out.exists()
    assert png_size(out) == (round(ERRORS_SIZE_IN[0] * DPI), round(ERRORS_SIZE_IN[1] * DPI))
    assert png_size(out) == (1200, 960)


def test_errors_shading_one_span_per_outage(series):
    fig = errors_figure(series)
    ax_e, ax_d, ax_g, ax_gl = fig.axes[:4]
    n_outages = len(outage_intervals(series.t_s, series.connected, DT))
    for ax in (ax_g, ax_gl):
        spans = [p for p in ax.patches if p.get_gid() == LINKS_DOWN_GID]
        assert len(spans) == n_outages == 20
        x0, x1 = spans[3].get_x(), spans[3].get_x() + spans[3].get_width()
        assert (x0, x1) == pytest.approx((30.0, 37.5))
    # coordination panel: gamma_12 and gamma_13, as in the paper
    lines = [ln for ln in ax_g.get_lines() if ln.get_label().startswith("γ")]
    assert [ln.get_label() for ln in lines] == ["γ12", "γ13"]
    np.testing.assert_allclose(lines[0].get_ydata(), series.gamma[:, 0] - series.gamma[:, 1])
    assert ax_gl.get_yscale() == "log" and ax_d.get_yscale() == "log"
    assert len(ax_e.get_lines()) == 3


def test_no_shading_when_always_connected():
    fig = errors_figure(make_series(np.ones(500, dtype=bool), K=500))
    assert not [p for ax in fig.axes for p in ax.patches if p.get_gid() == LINKS_DOWN_GID]


def test_trajectories_png_and_content(series, tmp_path):
    out = plot_trajectories(series, tmp_path / "sub" / "fig1.png")
    assert png_size(out) == (round(TRAJECTORIES_SIZE_IN[0] * DPI), round(TRAJECTORIES_SIZE_IN[1] * DPI))
    fig = trajectories_figure(series)
    ax3 = fig.axes[0]
    assert ax3.name == "3d"
    assert ax3.zaxis_inverted()  # down is drawn down
    formation = [ln for ln in ax3.get_lines() if ln.get_gid() == FORMATION_GID]
    assert len(formation) == 4  # t = 0, 50, 100, 150 s of a 199.9 s run
    np.testing.assert_allclose(formation[2].get_data_3d()[2], series.p_ned_m[1000, :, 2])
    solid = [ln for ln in ax3.get_lines() if ln.get_label().startswith("vehicle")]
    dashed = [ln for ln in ax3.get_lines() if ln.get_label().startswith("path")]
    assert len(solid) == len(dashed) == 3
    assert all(a.get_color() == b.get_color() for a, b in zip(solid, dashed))
    assert all(ln.get_linestyle() == "--" for ln in dashed)
    assert "synthetic" in fig._suptitle.get_text()


def test_formation_indices_every_50_s():
    t = np.arange(2001) * DT  # 0 .. 200 s inclusive
    np.testing.assert_array_equal(formation_indices(t), [0, 500, 1000, 1500, 2000])


def test_no_pyplot_state(series, tmp_path):
    plot_errors(series, tmp_path / "a.png")
    plot_trajectories(series, tmp_path / "b.png")
    if "matplotlib.pyplot" in sys.modules:
        assert sys.modules["matplotlib.pyplot"].get_fignums() == []


def test_designed_lag_line_and_transmission_rug(series):
    """The designed along-track lag is drawn on (a) where it is given; the transmission rug
    appears only when some vehicle skipped a tick."""
    from dataclasses import replace

    from ground_station.figures import DESIGNED_LAG_GID, TRANSMISSIONS_GID

    fig = errors_figure(series, e_expected_m=2.36)
    lag = [ln for ln in fig.axes[0].get_lines() if ln.get_gid() == DESIGNED_LAG_GID]
    assert len(lag) == 1 and lag[0].get_ydata()[0] == 2.36
    assert not [ln for ln in fig.axes[2].get_lines() if ln.get_gid() == TRANSMISSIONS_GID]
    sent = np.zeros_like(series.sent)
    sent[::20] = True
    fig = errors_figure(replace(series, sent=sent))
    rug = [ln for ln in fig.axes[2].get_lines() if ln.get_gid() == TRANSMISSIONS_GID]
    assert len(rug) == len(series.ids) and len(rug[0].get_xdata()) == sent[:, 0].sum()
    assert not [ln for ln in fig.axes[0].get_lines() if ln.get_gid() == DESIGNED_LAG_GID]


def test_vehicles_figure_draws_the_saturation_limits(series):
    from ground_station.operator_figures import vehicles_figure

    fig = vehicles_figure(series, np.array([400.0, 200.0, 200.0]))
    limits = [ln for ln in fig.axes[3].get_lines() if ln.get_gid() == "saturation"]
    assert sorted(ln.get_ydata()[0] for ln in limits) == [-1.0, 1.0]
    assert len(fig.axes[0].get_lines()) == len(series.ids)


# ----------------------------------------------------------------------------- large fleets
def _fleet_series(n: int):
    """The synthetic mission widened to n vehicles: vehicle k's errors scaled by 1 + k / n, so
    the last vehicles are the worst."""
    import dataclasses

    base = make_series()
    cols = np.arange(n) % 3
    scale = 1.0 + np.arange(n) / n
    per = lambda a: a[:, cols] * (scale if a.ndim == 2 else scale[:, None])   # noqa: E731
    gamma = base.gamma[:, cols] + 0.01 * np.arange(n) * np.exp(-0.01 * base.t_s)[:, None]
    return dataclasses.replace(
        base, ids=np.arange(1, n + 1), gamma=gamma, gamma_dot=base.gamma_dot[:, cols],
        z=base.z[:, cols], p_ned_m=base.p_ned_m[:, cols] + 60.0 * np.arange(n)[:, None],
        rpy_rad=base.rpy_rad[:, cols], v_body_m_s=base.v_body_m_s[:, cols],
        omega_body_rad_s=base.omega_body_rad_s[:, cols], e_body_m=base.e_body_m[:, cols],
        e_norm_m=per(base.e_norm_m), path_distance_m=per(base.path_distance_m),
        V=base.V[:, cols], u_cmd=base.u_cmd[:, cols], u_applied=base.u_applied[:, cols],
        saturated=base.saturated[:, cols], neighbours_heard=base.neighbours_heard[:, cols],
        sent=base.sent[:, cols], path_xyz_m=base.path_xyz_m[cols] + 60.0 * np.arange(n)[:, None, None])


def test_a_20_vehicle_fleet_is_drawn_as_a_band_and_its_worst_vehicles():
    from ground_station.figures import FLEET_BAND_GID, LINES_MAX, WORST

    ts = _fleet_series(20)
    fig = errors_figure(ts, e_expected_m=0.6)
    ax_e, ax_d, ax_g, ax_gl = fig.axes
    for ax in (ax_e, ax_d, ax_g):
        assert [c for c in ax.collections if c.get_gid() == FLEET_BAND_GID]
        assert len(ax.get_legend().get_texts()) <= LINES_MAX
    # the band spans every vehicle; the worst lines are the last vehicles (largest scale)
    band = next(c for c in ax_e.collections if c.get_gid() == FLEET_BAND_GID)
    ys = band.get_paths()[0].vertices[:, 1]
    assert ys.max() == pytest.approx(ts.e_norm_m.max()) and ys.min() == pytest.approx(ts.e_norm_m.min())
    labels = [t.get_text() for t in ax_e.get_legend().get_texts()]
    assert "‖e_20‖ (worst)" in labels and sum("‖e_" in s for s in labels) == WORST
    # (d): the worst pair with the first vehicle and every pair's spread, not 19 lines
    assert len(ax_gl.get_lines()) == 3
    spread = ts.gamma.max(axis=1) - ts.gamma.min(axis=1)
    assert any(np.allclose(ln.get_ydata(), spread) for ln in ax_gl.get_lines())
    traj = trajectories_figure(ts)
    assert len(traj.legends[0].get_texts()) == 4       # paths, vehicles, formation, start
