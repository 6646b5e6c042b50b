"""mission.figure_worker: the figures drawn by a forked worker are the figures drawn here;
a failing figure is named with its traceback; a dead worker does not lose the figures."""

from __future__ import annotations

import numpy as np
import pytest

from cpf.scenario import load_scenario
from mission.figure_worker import FigureError, FigureWorker
from mission.simulate import MissionSetup, run_mission

from ..integration.conftest import SCENARIOS


@pytest.fixture(scope="module")
def series(tmp_path_factory):
    import yaml

    path = tmp_path_factory.mktemp("fw") / "short.yaml"
    path.write_text(yaml.safe_dump({"extends": str(SCENARIOS / "paper.yaml"), "name": "fw",
                                    "duration_s": 20}))
    return run_mission(MissionSetup.build(load_scenario(path))).series


def _pixels(path):
    import matplotlib.image as mpimg

    return mpimg.imread(path)


def test_worker_draws_the_same_figures_side_by_side(series, tmp_path):
    from ground_station.figures import plot_errors, plot_trajectories

    with FigureWorker() as worker:
        written = worker.draw([("plot_errors", series, tmp_path / "e.png", {"e_expected_m": 2.36}),
                               ("plot_trajectories", series, tmp_path / "t.png", {})])
    assert written == [tmp_path / "e.png", tmp_path / "t.png"]
    assert worker._process.exitcode == 0           # drawn by the worker, not the fallback
    plot_errors(series, tmp_path / "e_here.png", e_expected_m=2.36)
    plot_trajectories(series, tmp_path / "t_here.png")
    for a, b in (("e.png", "e_here.png"), ("t.png", "t_here.png")):
        assert np.array_equal(_pixels(tmp_path / a), _pixels(tmp_path / b))


def test_a_failing_figure_is_named_with_its_traceback(series, tmp_path):
    with FigureWorker() as worker:
        with pytest.raises(FigureError) as err:
            worker.draw([("plot_trajectories", series, tmp_path / "t.png", {}),
                         ("plot_errors", series, tmp_path / "e.png", {"no_such_option": 1})])
    assert "plot_errors" in str(err.value) and "no_such_option" in str(err.value)
    assert (tmp_path / "t.png").is_file()          # the other one was drawn


def test_a_dead_worker_still_draws_the_figures_here(series, tmp_path):
    worker = FigureWorker()
    worker._process.kill()
    worker._process.join()
    assert worker.draw([("plot_trajectories", series, tmp_path / "t.png", {})]) == [tmp_path / "t.png"]
    assert (tmp_path / "t.png").stat().st_size > 10_000
    worker.close()


def test_a_worker_closed_without_a_job_exits():
    worker = FigureWorker()
    worker.close()
    assert worker._process.exitcode == 0


def test_start_returns_before_the_figures_are_drawn_and_finish_waits(series, tmp_path):
    """start() hands the jobs over and returns (the worker draws while the caller goes on);
    finish() returns the same paths once both files are written."""
    with FigureWorker() as worker:
        worker.start([("plot_errors", series, tmp_path / "e.png", {"e_expected_m": 2.36}),
                      ("plot_trajectories", series, tmp_path / "t.png", {})])
        assert not (tmp_path / "e.png").exists()       # drawing takes ~0.4 s; start took none
        written = worker.finish()
    assert written == [tmp_path / "e.png", tmp_path / "t.png"]
    assert all(p.stat().st_size > 10_000 for p in written)
    assert worker._process.exitcode == 0


def test_a_caller_that_fails_after_start_leaves_no_traceback_from_the_worker(series, tmp_path, capfd):
    """Issue 23: the caller's own error after start() (a disconnected graph refused while the
    metrics were written) ends the worker without waiting (issue 27: killed, with the figure it
    was drawing, so a signal's KeyboardInterrupt ends the program at once): the worker says
    nothing (it printed a BrokenPipeError traceback before the caller's one-line error)."""
    with pytest.raises(RuntimeError, match="the caller's own error"):
        with FigureWorker() as worker:
            worker.start([("plot_trajectories", series, tmp_path / "t.png", {})])
            raise RuntimeError("the caller's own error")
    assert not worker._process.is_alive() and worker._process.exitcode is not None
    err = capfd.readouterr().err
    assert "Traceback" not in err and "BrokenPipeError" not in err, err
