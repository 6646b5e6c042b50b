"""``cpf sweep`` as real processes on Dask: the embedded cluster, an interrupted sweep resumed,
a failing run, an existing cluster (``dask scheduler`` + ``dask worker`` processes), Lemma 4
against every run. One small sweep (3 loss rates x 2 values of delta1, one of which the mission
refuses at run time, x 2 seeds, 30 s missions) run once uninterrupted is the reference."""

from __future__ import annotations

import contextlib
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest
import yaml

from mission.sweep.dataset import part_paths, read_rows

from .conftest import ROOT, SCENARIOS, free_port, pid_alive

N_RUNS = 12
BAD_DELTA1 = -0.05          # Delta can become singular: MissionSetup.build refuses it


def _write_sweep(tmp: Path) -> Path:
    path = tmp / "small.yaml"
    path.write_text(yaml.safe_dump({
        "scenario": str(SCENARIOS / "paper_bernoulli50.yaml"),
        "vary": {"link.loss_prob": [0.0, 0.3, 0.6], "controller.delta1_m_s": [-0.5, BAD_DELTA1],
                 "duration_s": [30]},
        "sample": "grid", "seeds": 2}, sort_keys=False))
    return path


def _env() -> dict:
    return {"MPLBACKEND": "Agg", "PATH": f"{Path(sys.executable).parent}:/usr/bin:/bin",
            "HOME": os.environ.get("HOME", "/tmp")}


def _cpf(*args: str) -> list[str]:
    return [sys.executable, "-m", "cli", *args]


def _run(*args: str, timeout_s: float = 400) -> subprocess.CompletedProcess:
    return subprocess.run(_cpf(*args), capture_output=True, text=True, cwd=ROOT, env=_env(),
                          timeout=timeout_s)


def _comparable(out: Path) -> list[dict]:
    return [{k: v for k, v in r.items() if k != "wall_time_s"} for r in read_rows(out)]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The small sweep, uninterrupted, on the embedded cluster (2 workers, 2 runs a task)."""
    tmp = tmp_path_factory.mktemp("sweep")
    sweep = _write_sweep(tmp)
    out = tmp / "ref"
    r = _run("sweep", str(sweep), "--out", str(out), "--workers", "2", "--chunk", "2")
    assert r.returncode == 0, r.stderr
    return sweep, out, r


def test_every_run_is_a_row_and_a_failing_run_is_its_error(reference):
    sweep, out, r = reference
    rows = read_rows(out)
    assert [row["run"] for row in rows] == list(range(N_RUNS))
    assert len(part_paths(out)) == N_RUNS // 2                   # one part per chunk of 2
    failed = [row for row in rows if row["vary.controller.delta1_m_s"] == BAD_DELTA1]
    assert len(failed) == 6 and all(row["status"] == "error" for row in failed)
    assert all("controller.delta1_m_s" in row["error"] and "singular" in row["error"] for row in failed)
    ok = [row for row in rows if row["vary.controller.delta1_m_s"] != BAD_DELTA1]
    assert all(row["status"] == "ok" and row["error"] is None for row in ok)
    for row in ok:      # every metrics.json key, flattened, and the measured ones by name
        assert row["alpha_hat"] == row["alpha_measured"] and row["T0_s"] == row["T0_measured"]
        assert row["decay_rate_per_s"] == row["decay_rate_measured"] > 0
        assert row["vehicles.2.packets_sent"] == 300 and row["duration_s"] == 30.0
        assert row["wall_time_s"] > 0
    assert len({row["seed"] for row in rows}) == N_RUNS
    assert "12 runs: 0 already there, 12 run now (0 diverged, 6 failed)" in r.stdout
    summary = (out / "summary.md").read_text()
    assert "6 failed" in summary and (out / "summary.png").stat().st_size > 10_000


def test_every_run_decays_at_least_at_lemma4s_rate_where_alpha_hat_meets_the_bound(reference):
    """Lemma 4: with alpha < lambda_c/(lambda_c+lambda_d), ||x_c|| decays at least at
    ((1-alpha)lambda_c - alpha lambda_d)/2; the measured alpha-hat of each run is its alpha."""
    _, out, _ = reference
    rows = [r for r in read_rows(out) if r["status"] == "ok"]
    lc, ld = rows[0]["lambda_c"], rows[0]["lambda_d"]
    bound = lc / (lc + ld)
    meets = [r for r in rows if r["alpha_hat"] < bound]
    assert len(meets) >= 4 and any(r["alpha_hat"] > 0.5 for r in meets)   # loss 0 and 0.3 at least
    for r in meets:
        assert r["lemma4_holds"] is True
        guaranteed = ((1 - r["alpha_hat"]) * lc - r["alpha_hat"] * ld) / 2
        assert r["decay_rate_guaranteed"] == pytest.approx(guaranteed, rel=1e-12)
        assert r["decay_rate_per_s"] >= guaranteed, r
    assert "of them measured decay below the guarantee: 0" in (out / "summary.md").read_text()


def test_report_redraws_from_the_dataset_alone(reference, tmp_path):
    _, out, _ = reference
    (out / "summary.png").unlink()
    r = _run("sweep", "report", str(out))
    assert r.returncode == 0, r.stderr
    assert (out / "summary.png").stat().st_size > 10_000


def test_a_sweep_killed_halfway_and_rerun_has_exactly_the_rows_of_an_uninterrupted_one(reference, tmp_path):
    """SIGKILL of the parent halfway; a rerun stopped by SIGTERM (exit 130, its cluster closed);
    a rerun to the end: exactly the rows of the uninterrupted sweep."""
    sweep, ref_out, _ = reference
    out = tmp_path / "killed"
    _start_and_stop(sweep, out, 2, signal.SIGKILL)               # no chance to close anything
    parts = len(part_paths(out))
    term = _start_and_stop(sweep, out, parts + 1, signal.SIGTERM)    # Ctrl-C's way out: all closed
    assert term.returncode == 130 and "sweep interrupted" in term.stderr
    assert term.stderr.count("\n") == 1, term.stderr
    parts = len(part_paths(out))
    r = _run("sweep", str(sweep), "--out", str(out), "--workers", "2")
    assert r.returncode == 0, r.stderr
    there, now = (int(w) for w in re.search(r"(\d+) already there, (\d+) run now", r.stdout).groups())
    assert there >= parts and there + now == N_RUNS and now > 0      # only the missing runs ran
    assert _comparable(out) == _comparable(ref_out)
    again = _run("sweep", str(sweep), "--out", str(out), "--quiet")     # all there: nothing runs
    assert again.returncode == 0 and _comparable(out) == _comparable(ref_out)


def _start_and_stop(sweep: Path, out: Path, parts: int, sig: int) -> subprocess.CompletedProcess:
    """Start the sweep (one worker, one run a task), send ``sig`` once ``parts`` part files are
    there; check the sweep had not finished and that every process it started has ended."""
    proc = subprocess.Popen(_cpf("sweep", str(sweep), "--out", str(out), "--workers", "1",
                                 "--chunk", "1", "--quiet"),
                            cwd=ROOT, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True)
    family: set[int] = set()
    try:
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline and proc.poll() is None:
            with contextlib.suppress(psutil.Error):
                family |= {c.pid for c in psutil.Process(proc.pid).children(recursive=True)}
            if out.exists() and len(part_paths(out)) >= parts:
                break
            time.sleep(0.02)
        assert proc.poll() is None, "the sweep ended before the signal"
        os.kill(proc.pid, sig)
        _, err = proc.communicate(timeout=60)
        assert parts <= len(part_paths(out)) < N_RUNS
        deadline = time.monotonic() + 20           # its workers end with it
        while any(pid_alive(p) for p in family) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert family and not [p for p in family if pid_alive(p)]
        return subprocess.CompletedProcess(proc.args, proc.returncode, "", err)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
        for pid in family:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)


def _wait_listening(port: int, proc: subprocess.Popen, timeout_s: float = 60) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.stderr.read() if proc.stderr else "exited"
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.1)
    raise AssertionError(f"nothing listens on 127.0.0.1:{port}")


def test_an_existing_cluster_gives_the_rows_of_the_embedded_one(reference, tmp_path):
    """``dask scheduler`` and one ``dask worker`` started as processes on 127.0.0.1."""
    sweep, ref_out, _ = reference
    dask = str(Path(sys.executable).parent / "dask")
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    logs = [open(tmp_path / "scheduler.log", "w"), open(tmp_path / "worker.log", "w")]
    procs: list[subprocess.Popen] = []
    try:
        procs.append(subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", str(port),
                                       "--no-dashboard"], cwd=ROOT, env=_env(),
                                      stdout=logs[0], stderr=subprocess.STDOUT))
        _wait_listening(port, procs[0])
        procs.append(subprocess.Popen([dask, "worker", address, "--nworkers", "1", "--nthreads", "1",
                                       "--host", "127.0.0.1", "--no-dashboard"], cwd=ROOT,
                                      env=_env(), stdout=logs[1], stderr=subprocess.STDOUT))
        out = tmp_path / "remote"
        r = _run("sweep", str(sweep), "--out", str(out), "--scheduler", address, "--chunk", "3")
        assert r.returncode == 0, r.stderr + (tmp_path / "worker.log").read_text()[-2000:]
        assert _comparable(out) == _comparable(ref_out)
        assert all(p.poll() is None for p in procs)          # the cluster outlives the sweep
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
                try:
                    p.wait(15)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait(5)
        for f in logs:
            f.close()


def test_no_scheduler_at_the_address_is_one_line(tmp_path, reference):
    sweep, _, _ = reference
    r = _run("sweep", str(sweep), "--out", str(tmp_path / "o"), "--scheduler",
             f"tcp://127.0.0.1:{free_port()}", timeout_s=120)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "--scheduler" in r.stderr
