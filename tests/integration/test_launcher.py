"""The launcher's supervisor with real processes: the real ``cpf router`` and ``python -c`` stand-ins.

Each stand-in opens a Zenoh client session (endpoints from CPF_ZENOH_CONNECT, set by the
supervisor), optionally checks that the previous service's liveliness token is already alive
(evidence of ordered start seen from the child's side), declares its own token, then behaves as
told: exit with a code after a delay, hang until SIGTERM, ignore SIGTERM, withdraw its token, or
die before declaring anything.
"""

from __future__ import annotations

import io
import os
import signal
import socket
import sys
import threading
import time

import pytest

from cpf.proc import STACKS_SIGNAL
from deploy.launcher import LaunchError, Outcome, Supervisor, describe_returncode, install_signal_handlers
from deploy.services import Service

STAND_IN = r"""
import signal, sys, threading, time
import zenoh
from cpf.zbus import client_config
key, mode, after_s, code, expect = sys.argv[1], sys.argv[2], float(sys.argv[3]), int(sys.argv[4]), sys.argv[5]
stop = threading.Event()
signal.signal(signal.SIGTERM, signal.SIG_IGN if mode == "ignore-term" else (lambda *_: stop.set()))
if mode == "ignore-term":          # as every cpf process does (cpf.proc.stop_on_signals)
    import faulthandler
    faulthandler.register(signal.SIGUSR1, all_threads=True)
print(f"start {time.monotonic():.6f}")
if mode == "die-early":
    print("boom: configuration is wrong")
    sys.exit(code)
with zenoh.open(client_config()) as s:
    if expect != "-":
        alive = [r for r in s.liveliness().get(expect, timeout=2.0) if r.ok is not None]
        print(f"expect-alive {bool(alive)}")
    token = s.liveliness().declare_token(key)
    print("token declared")
    if mode == "exit":
        stop.wait(after_s)
        print(f"exiting with {code}")
        sys.exit(code)
    if mode == "withdraw":
        stop.wait(after_s)
        token.undeclare()
        print("token withdrawn")
    if mode == "ignore-term":
        threading.Event().wait(60.0)
    stop.wait(60.0)
    if mode == "slow-term":           # finishing its files: takes after_s after SIGTERM
        time.sleep(after_s)
    print("terminated cleanly")
"""


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def key_of(name: str) -> str:
    return f"cpf/launchtest/alive/{name}"


def router(port: int) -> Service:
    return Service("router", "router", ("router", "--listen", f"tcp/127.0.0.1:{port}"), None)


def stand_in(name: str, mode: str, *, after_s: float = 0.0, code: int = 0, expect: str = "-",
             role: str = "agent", alive_key: str | None = None) -> Service:
    """A service whose argv is ``-c STAND_IN ...`` (run by ``command`` below)."""
    return Service(name, role, ("-c", STAND_IN, key_of(name), mode, str(after_s), str(code), expect),
                   alive_key or key_of(name))


def command(service: Service) -> list[str]:
    """The real ``cpf`` for the router, ``python -c`` for the stand-ins."""
    if service.role == "router":
        return [sys.executable, "-m", "cli", *service.argv]
    return [sys.executable, *service.argv]


def supervisor(services: list[Service], port: int, log: io.StringIO, **kw) -> Supervisor:
    return Supervisor(services, connect=[f"tcp/127.0.0.1:{port}"], log=log, command=command,
                      start_timeout_s=kw.pop("start_timeout_s", 20.0), **kw)


def assert_none_left(sup: Supervisor) -> None:
    """Every child reaped by the supervisor, and no such process exists any more."""
    assert sup.children
    for name, child in sup.children.items():
        assert child.returncode is not None, name
        with pytest.raises(ProcessLookupError):
            os.kill(child.pid, 0)
        with pytest.raises(ChildProcessError):
            os.waitpid(child.pid, os.WNOHANG)
        assert not child.reader.is_alive(), name


def lines_of(log: io.StringIO, name: str) -> list[str]:
    prefix = f"[{name}] "
    return [line[len(prefix):] for line in log.getvalue().splitlines() if line.startswith(prefix)]


def wait_line(log: io.StringIO, name: str, line: str, timeout_s: float = 10.0) -> bool:
    """Until ``name`` has said ``line`` (its log reader forwards it), at most timeout_s."""
    deadline, looked = time.monotonic() + timeout_s, threading.Event()
    while line not in lines_of(log, name):
        if time.monotonic() > deadline:
            return False
        looked.wait(0.01)          # a StringIO says nothing when written to: look again
    return True


def test_ordered_start_prefixed_logs_and_a_sigkilled_agent_under_continue():
    port, log = free_port(), io.StringIO()
    services = [router(port),
                stand_in("netem", "term", role="netem"),
                stand_in("agent-1", "exit", after_s=2.0, code=0, expect=key_of("netem")),
                stand_in("agent-2", "term", expect=key_of("agent-1"))]
    sup = supervisor(services, port, log)
    try:
        with sup:
            assert sup.start() is True
            assert list(sup.children) == [s.name for s in services]
            # the supervisor sees a token as soon as it is declared: the child's line follows
            assert wait_line(log, "agent-2", "token declared")
            kids = list(sup.children.values())
            for before, after in zip(kids, kids[1:]):
                assert before.ready_at is not None
                assert before.started_at <= before.ready_at <= after.started_at
            # the children's own view: each stand-in started after the previous was ready and
            # saw the previous token alive
            for before, after in zip(kids[1:], kids[2:]):
                t_start = float(next(l for l in lines_of(log, after.name) if l.startswith("start "))[6:])
                assert t_start >= before.ready_at
                assert "expect-alive True" in lines_of(log, after.name)

            os.kill(sup.children["agent-2"].pid, signal.SIGKILL)
            outcome = sup.wait(threading.Event(), until_exit=["agent-1", "agent-2"], on_failure="continue")
            assert outcome.failed == [("agent-2", -signal.SIGKILL)]
            assert outcome.exited == {"agent-2": -signal.SIGKILL, "agent-1": 0}
            assert outcome.lost == [] and not outcome.stopped_by_signal
            assert outcome.exit_code() == 1
            assert "exiting with 0" in lines_of(log, "agent-1")
            assert "agent-2 failed: killed by SIGKILL" in lines_of(log, "launch")
            assert sup.children["netem"].returncode is None  # kept running under "continue"
    finally:
        sup.stop_all()
    assert_none_left(sup)
    # SIGTERM in reverse order: netem exits cleanly before the router is signalled
    assert sup.returncodes() == {"router": 0, "netem": 0, "agent-1": 0, "agent-2": -signal.SIGKILL}
    assert "terminated cleanly" in lines_of(log, "netem")
    # the real router's own output, forwarded (it prints once its router session is open, ~0.5 s
    # after clients can already connect)
    assert any(line.startswith(f"router listening on tcp/127.0.0.1:{port} (zid ")
               for line in lines_of(log, "router"))
    launch = lines_of(log, "launch")
    assert launch.index("stopping netem (SIGTERM)") < launch.index("stopping router (SIGTERM)")
    assert "stopping agent-1 (SIGTERM)" not in launch


def test_a_stage_starts_together_and_the_next_stage_waits_for_all_of_it():
    """Services of one stage are all spawned before any of them is ready; the next stage starts
    only once every service of the stage before is ready (and sees their tokens)."""
    from dataclasses import replace

    port, log = free_port(), io.StringIO()
    services = [router(port),
                replace(stand_in("netem", "term", role="netem"), stage=1),
                replace(stand_in("plant-1", "term", role="plant"), stage=1),
                replace(stand_in("agent-1", "term", expect=key_of("plant-1")), stage=2),
                replace(stand_in("agent-2", "term", expect=key_of("netem")), stage=2)]
    with supervisor(services, port, log) as sup:
        assert sup.start() is True
        kids = sup.children
        for a, b in (("netem", "plant-1"), ("agent-1", "agent-2")):
            assert kids[b].started_at < kids[a].ready_at       # started together
        first_ready = max(kids[n].ready_at for n in ("netem", "plant-1"))
        assert min(kids[n].started_at for n in ("agent-1", "agent-2")) >= first_ready
        for name in ("agent-1", "agent-2"):
            assert "expect-alive True" in lines_of(log, name)
    assert_none_left(sup)


def test_a_failing_child_is_named_with_its_code_and_everything_stops():
    port, log = free_port(), io.StringIO()
    services = [router(port), stand_in("plant-1", "term", role="plant"),
                stand_in("agent-1", "exit", after_s=0.3, code=3)]
    with supervisor(services, port, log) as sup:
        assert sup.start()
        outcome = sup.wait(threading.Event(), until_exit=["agent-1"])  # on_failure="stop"
        assert outcome.failed == [("agent-1", 3)] and outcome.exited == {"agent-1": 3}
        assert "agent-1 failed: exit code 3" in lines_of(log, "launch")
        assert sup.children["plant-1"].returncode is None
    assert_none_left(sup)
    assert sup.returncodes()["plant-1"] == 0


def test_stop_event_stops_all_and_sigkills_one_that_ignores_sigterm():
    port, log = free_port(), io.StringIO()
    services = [router(port), stand_in("netem", "term", role="netem"),
                stand_in("stubborn", "ignore-term"), stand_in("agent-1", "term")]
    stop = threading.Event()
    with supervisor(services, port, log) as sup:
        assert sup.start(stop)
        pids = sup.pids()
        # a real cpf process (the router) writes its stacks on STACKS_SIGNAL; a stand-in that
        # does not register it is not sent it
        assert sup.children["router"].catches(STACKS_SIGNAL)
        assert not sup.children["agent-1"].catches(STACKS_SIGNAL)
        restore = install_signal_handlers(stop)
        try:
            os.kill(os.getpid(), signal.SIGINT)  # what Ctrl-C does to the launcher
            outcome = sup.wait(stop, until_exit=["agent-1"])
        finally:
            restore()
        assert stop.is_set()
        assert outcome == Outcome(stopped_by_signal=True) and outcome.exit_code() == 130
        t0 = time.monotonic()
        sup.stop_all(timeout_s=2.0)
        elapsed_s = time.monotonic() - t0
    assert elapsed_s < 5.0
    assert_none_left(sup)
    assert sup.pids() == pids
    assert sup.returncodes() == {"router": 0, "netem": 0, "stubborn": -signal.SIGKILL, "agent-1": 0}
    assert "stubborn ignored SIGTERM for 2 s: its thread stacks follow, then SIGKILL" in lines_of(log, "launch")
    stacks = lines_of(log, "stubborn")           # where it hung, in the log before SIGKILL
    assert any(line.startswith("Current thread 0x") for line in stacks), stacks
    assert any('in wait' in line for line in stacks), stacks


def test_a_child_that_dies_before_readiness_raises_launch_error_naming_it():
    port, log = free_port(), io.StringIO()
    services = [router(port), stand_in("plant-1", "die-early", code=5, role="plant"),
                stand_in("agent-1", "term")]
    with pytest.raises(LaunchError) as err:
        with supervisor(services, port, log) as sup:
            sup.start()
    assert err.value.service == "plant-1" and err.value.returncode == 5
    assert "plant-1" in str(err.value) and "exit code 5" in str(err.value)
    assert "boom: configuration is wrong" in err.value.tail
    assert list(sup.children) == ["router", "plant-1"]  # agent-1 never started
    assert_none_left(sup)


def test_router_that_cannot_listen_raises_launch_error():
    # a stale router already answers on the port: refused before starting a second one
    port, log = free_port(), io.StringIO()
    with supervisor([router(port)], port, log) as first:
        assert first.start()
        with pytest.raises(LaunchError) as err:
            with supervisor([router(port), stand_in("agent-1", "term")], port, io.StringIO()) as sup:
                sup.start()
        assert err.value.service == "router" and "already answers" in str(err.value)
        assert sup.children == {}
    assert_none_left(first)

    # the port is taken by something that is not Zenoh: the router exits 2 and says why
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port, log = busy.getsockname()[1], io.StringIO()
        with pytest.raises(LaunchError) as err:
            with supervisor([router(port), stand_in("agent-1", "term")], port, log) as sup:
                sup.start()
    assert err.value.service == "router" and err.value.returncode == 2
    assert any("cpf: error: --listen" in line and "is in use" in line for line in err.value.tail)
    assert list(sup.children) == ["router"]
    assert_none_left(sup)


def test_start_timeout_and_lost_liveliness():
    port, log = free_port(), io.StringIO()
    # declares a different key than the one the supervisor waits for
    silent = stand_in("silent", "term", alive_key=key_of("something-else"))
    with pytest.raises(LaunchError) as err:
        with supervisor([router(port), silent], port, log, start_timeout_s=1.5) as sup:
            sup.start()
    assert err.value.service == "silent" and err.value.returncode is None
    assert "not ready within 1.5 s" in str(err.value)
    assert_none_left(sup)

    port, log = free_port(), io.StringIO()
    services = [router(port), stand_in("agent-1", "withdraw", after_s=0.3)]
    with supervisor(services, port, log, lost_grace_s=0.5) as sup:
        assert sup.start()
        outcome = sup.wait(threading.Event(), until_exit=["agent-1"])
        assert outcome.lost == ["agent-1"] and outcome.failed == [] and outcome.exit_code() == 1
        assert sup.children["agent-1"].returncode is None
        assert "token withdrawn" in lines_of(log, "agent-1")
    assert_none_left(sup)
    assert sup.returncodes()["agent-1"] == 0


def test_describe_returncode():
    assert describe_returncode(3) == "exit code 3"
    assert describe_returncode(-9) == "killed by SIGKILL"
    assert describe_returncode(None) == "running"


def test_a_launcher_never_runs_on_another_launchers_router(monkeypatch):
    """Issue 8, defect 8: two launches on one port at once. The check that nothing answers
    before the router starts can pass for both (a race, simulated here by skipping it); the
    second launcher's session then reaches the first one's router while its own router is still
    starting. It must notice (the Zenoh id its router printed is not the one answering) and
    refuse, starting nothing of its fleet."""
    port = free_port()
    with supervisor([router(port)], port, io.StringIO()) as first:
        assert first.start()
        monkeypatch.setattr(Supervisor, "_check_no_router_answers", lambda self, service: None)
        with pytest.raises(LaunchError) as err:
            with supervisor([router(port), stand_in("agent-1", "term")], port, io.StringIO()) as sup:
                sup.start()
        assert err.value.service == "router"
        assert list(sup.children) == ["router"]            # agent-1 never started
        assert_none_left(sup)
        first_session = first._session
        assert first_session is not None and first.children["router"].returncode is None
    assert_none_left(first)


def test_the_recorder_gets_time_to_finish_its_files():
    """The recorder's role: 30 s from SIGTERM to SIGKILL (a stand-in that takes 6 s to finish
    is not killed, where the default 5 s would have killed it)."""
    from dataclasses import replace
    from pathlib import Path

    from cpf.scenario import load_scenario
    from deploy.services import mission_services

    paper = Path(__file__).resolve().parents[2] / "deploy" / "scenarios" / "paper.yaml"
    by_role = {s.role: s for s in mission_services(paper, load_scenario(paper), out_dir="out")}
    assert by_role["recorder"].stop_grace_s == 30.0 and by_role["agent"].stop_grace_s == 5.0

    port, log = free_port(), io.StringIO()
    slow = replace(stand_in("recorder", "slow-term", after_s=6.0, role="recorder"), stop_grace_s=30.0)
    with supervisor([router(port), slow], port, log) as sup:
        assert sup.start() is True
        sup.stop_all()
    assert sup.children["recorder"].returncode == 0, log.getvalue()
    assert "terminated cleanly" in lines_of(log, "recorder")
    assert "SIGKILL" not in log.getvalue()
    assert_none_left(sup)
