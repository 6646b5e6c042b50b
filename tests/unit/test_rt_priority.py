"""What a long realtime run asks of the OS: ``--rt-priority`` (SCHED_FIFO for a process's loop
and the threads it starts, checked before anything starts, a clear line where the OS does not
grant it) and the recorder's malloc arena limit."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from cpf.checks import check_rt_priority
from cpf.errors import ConfigError
from deploy.services import mission_services
from cpf.scenario import load_scenario

from tests.integration.conftest import SCENARIOS

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


@pytest.mark.parametrize("bad", [0, -1, 100, 1000])
def test_a_priority_outside_sched_fifo_is_refused(bad):
    with pytest.raises(ConfigError, match=rf"--rt-priority {bad}: a SCHED_FIFO priority is 1-99"):
        check_rt_priority(bad)
    check_rt_priority(None)
    check_rt_priority(1)
    check_rt_priority(99)


def test_the_cli_refuses_it_in_one_line_with_exit_2():
    done = subprocess.run([sys.executable, "-m", "cli", "agent", str(SCENARIOS / "paper.yaml"),
                           "--vehicle", "1", "--rt-priority", "0"], cwd=ROOT, capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 2, done
    lines = [ln for ln in done.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "--rt-priority 0" in lines[0], done.stderr


CHILD = r"""
import os, threading
from cpf.proc import set_rt_priority
granted = set_rt_priority(7, "test")
seen = {}
t = threading.Thread(target=lambda: seen.update(policy=os.sched_getscheduler(0),
                                                prio=os.sched_getparam(0).sched_priority))
t.start(); t.join()
print(granted, os.sched_getscheduler(0) == os.SCHED_FIFO, seen["policy"] == os.SCHED_FIFO, seen["prio"])
"""


def test_the_loop_and_the_threads_it_starts_run_under_sched_fifo():
    done = subprocess.run([sys.executable, "-c", CHILD], cwd=ROOT, capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 0, done.stderr
    out = done.stdout.strip().splitlines()
    if out[-1].startswith("False"):          # not root, no CAP_SYS_NICE: said, and runs on
        assert "--rt-priority 7: not permitted" in done.stdout, done.stdout
        assert out[-1] == "False False False 0"
    else:
        assert out[-1] == "True True True 7"


def _rt(service) -> str | None:
    argv = service.argv
    return argv[argv.index("--rt-priority") + 1] if "--rt-priority" in argv else None


def test_realtime_the_launcher_gives_it_to_the_agents_only():
    sc = load_scenario(SCENARIOS / "paper.yaml")
    services = mission_services(SCENARIOS / "paper.yaml", sc, out_dir="out", clock="realtime",
                                rt_priority=10)
    assert {s.name: _rt(s) for s in services} == {
        "router": None, "netem": None, "recorder": None, **{f"plant-{v}": None for v in (1, 2, 3)},
        **{f"agent-{v}": "10" for v in (1, 2, 3)}}
    plain = mission_services(SCENARIOS / "paper.yaml", sc, out_dir="out", clock="realtime")
    assert not any("--rt-priority" in s.argv for s in plain)


@pytest.mark.parametrize("plant", ["zenoh", "mavlink"])
def test_lockstep_the_whole_tick_chain_gets_it_and_the_recorder_not(plant):
    """In lockstep every tick waits on router, netem, plant and agent: all at the priority."""
    sc = load_scenario(SCENARIOS / "paper.yaml")
    services = mission_services(SCENARIOS / "paper.yaml", sc, out_dir="out", rt_priority=12,
                                plant=plant)
    assert {s.name: _rt(s) for s in services} == {
        "router": "12", "netem": "12", "recorder": None, **{f"plant-{v}": "12" for v in (1, 2, 3)},
        **{f"agent-{v}": "12" for v in (1, 2, 3)}}
    assert not any("--rt-priority" in s.argv for s in mission_services(
        SCENARIOS / "paper.yaml", sc, out_dir="out", plant=plant))


def test_every_router_of_a_multi_host_fleet_gets_it_in_lockstep(tmp_path):
    from deploy.hosts import host_services, load_hosts

    sc = load_scenario(SCENARIOS / "paper.yaml")
    hosts_file = tmp_path / "hosts.yaml"
    hosts_file.write_text("""hosts:
  a: {listen: [tcp/127.0.0.1:7601], services: [netem, recorder, plant-3, agent-3]}
  b: {listen: [tcp/127.0.0.1:7602], connect: [tcp/127.0.0.1:7601], services: [plant-1, agent-1]}
  c: {listen: [tcp/127.0.0.1:7603], connect: [tcp/127.0.0.1:7601], services: [plant-2, agent-2]}
""")
    hosts = load_hosts(hosts_file, mission_services(SCENARIOS / "paper.yaml", sc, out_dir="out"))
    services = mission_services(SCENARIOS / "paper.yaml", sc, out_dir="out", rt_priority=10)
    for host in "abc":
        router = host_services(services, hosts, host)[0]
        assert router.name == f"router-{host}" and _rt(router) == "10", router


ARENAS = r"""
import ctypes, sys, threading
from cpf.proc import tame_malloc
if sys.argv[1] == "limit":
    assert tame_malloc(1)
go = threading.Barrier(4)
def work():
    go.wait()
    keep = [bytes(4096 + i) for i in range(2000)]     # malloc's, not pymalloc's, memory
    del keep
threads = [threading.Thread(target=work) for _ in range(4)]
[t.start() for t in threads]
[t.join() for t in threads]
ctypes.CDLL(None).malloc_stats()                     # one "Arena N:" block per arena, on stderr
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_the_recorder_s_arena_limit_holds_threads_to_it():
    import platform

    if platform.libc_ver()[0] != "glibc":
        pytest.skip("not glibc")

    def arenas(mode: str) -> int:
        done = subprocess.run([sys.executable, "-c", ARENAS, mode], cwd=ROOT, capture_output=True,
                              text=True, timeout=60)
        assert done.returncode == 0, done.stderr
        return sum(1 for ln in done.stderr.splitlines() if ln.startswith("Arena "))

    assert arenas("free") > 1          # threads allocating at once get arenas of their own
    assert arenas("limit") == 1
