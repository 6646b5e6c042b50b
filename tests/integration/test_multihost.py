"""A fleet over three hosts, each a network namespace this test makes (``ip netns``), joined by
veth links to a topside host, one Zenoh router per host (``cpf launch --hosts FILE --host
NAME``): vehicle 1 on auv1, vehicle 2 on auv2, netem, vehicle 3 and the recorder on topside.

The namespaces, their links and addresses exist only for the test and are removed on every path
out; every address used is inside them (nothing is routed out of a namespace)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import uuid
from pathlib import Path

import pytest
import yaml

from .conftest import ROOT, SCENARIOS, LaunchedGroup, write_scenario
from .test_distributed import _assert_close, _simulate

PORT = 7447          # each namespace has its own loopback and addresses: no clash with the host
SUBNETS = {"auv1": ("10.211.1.1", "10.211.1.2"), "auv2": ("10.211.2.1", "10.211.2.2")}


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, text=True, timeout=10)


def _netns_usable() -> str | None:
    if shutil.which("ip") is None:
        return "no ip command"
    if os.geteuid() != 0:
        return "network namespaces need root"
    return None


class Hosts:
    """auv1, auv2 and topside as namespaces; auv<i> has a veth link to topside."""

    def __init__(self) -> None:
        tag = uuid.uuid4().hex[:6]
        self.ns = {h: f"cpf{tag}{h[0]}{h[-1]}" for h in ("auv1", "auv2", "topside")}
        self.links: dict[str, tuple[str, str]] = {}
        self.made: list[str] = []
        try:
            for name in self.ns.values():
                _ip("netns", "add", name)
                self.made.append(name)
                _ip("-n", name, "link", "set", "lo", "up")
            top = self.ns["topside"]
            for host, (addr, top_addr) in SUBNETS.items():
                a, b = f"v{tag}{host[-1]}a", f"v{tag}{host[-1]}b"
                _ip("link", "add", a, "netns", self.ns[host], "type", "veth", "peer", "name", b,
                    "netns", top)
                _ip("-n", self.ns[host], "addr", "add", f"{addr}/30", "dev", a)
                _ip("-n", top, "addr", "add", f"{top_addr}/30", "dev", b)
                _ip("-n", self.ns[host], "link", "set", a, "up")
                _ip("-n", top, "link", "set", b, "up")
                self.links[host] = (a, b)
        except BaseException:
            self.remove()
            raise

    def set_link(self, host: str, up: bool) -> None:
        """Take auv<i>'s link to topside down (both ends) or bring it back."""
        a, b = self.links[host]
        _ip("-n", self.ns[host], "link", "set", a, "up" if up else "down")
        _ip("-n", self.ns["topside"], "link", "set", b, "up" if up else "down")

    def remove(self) -> None:
        """Delete every namespace made (their veth links go with them)."""
        for name in reversed(self.made):
            subprocess.run(["ip", "netns", "del", name], capture_output=True, timeout=10)
        self.made.clear()

    def hosts_file(self, path: Path, proto: str = "tcp") -> Path:
        top = [f"{proto}/{SUBNETS[h][1]}:{PORT}" for h in SUBNETS]
        data = {"hosts": {
            "topside": {"listen": [f"{proto}/127.0.0.1:{PORT}", *top],
                        "services": ["netem", "recorder", "plant-3", "agent-3"]},
            **{h: {"listen": [f"{proto}/127.0.0.1:{PORT}", f"{proto}/{SUBNETS[h][0]}:{PORT}"],
                   "connect": [f"{proto}/{SUBNETS[h][1]}:{PORT}"],
                   "services": [f"plant-{h[-1]}", f"agent-{h[-1]}"]} for h in SUBNETS}}}
        path.write_text(yaml.safe_dump(data))
        return path


class HostLaunch(LaunchedGroup):
    """``cpf launch --hosts FILE --host NAME`` inside a host's namespace, always stopped."""

    def __init__(self, hosts: Hosts, host: str, scenario: Path, hosts_file: Path, out: Path,
                 *extra: str) -> None:
        env = {**os.environ, "MPLBACKEND": "Agg", "PYTHONUNBUFFERED": "1"}
        env.pop("CPF_ZENOH_CONNECT", None)
        self._start(["ip", "netns", "exec", hosts.ns[host], sys.executable, "-m", "cli",
                     "launch", str(scenario), "--out", str(out), "--hosts", str(hosts_file),
                     "--host", host, "--no-views", *extra],
                    out, out.parent / f"{host}.log", env)


@pytest.fixture
def hosts():
    why = _netns_usable()
    if why:
        pytest.skip(why)
    made = Hosts()
    launches: list[HostLaunch] = []
    try:
        yield made, launches
    finally:
        for run in launches:
            run.stop()
        made.remove()
        listed = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
        assert not any(name in listed for name in made.ns.values()), listed


def _start_fleet(made: Hosts, launches: list, scenario: Path, tmp_path: Path, *extra: str,
                 secure: bool = False):
    hosts_file = made.hosts_file(tmp_path / "hosts.yaml", "tls" if secure else "tcp")
    if secure:     # a certificate per service and per host's router; mTLS and ACL everywhere
        from deploy.secure_configs import secure_init

        secure_init(tmp_path / "pki", scenario, listen=f"tls/127.0.0.1:{PORT}",
                    hosts_file=hosts_file)
        extra = (*extra, "--secure", str(tmp_path / "pki"))
    runs = {}
    for host in ("topside", "auv1", "auv2"):
        runs[host] = HostLaunch(made, host, scenario, hosts_file, tmp_path / host, *extra)
        launches.append(runs[host])
    return runs


@pytest.mark.parametrize("secure", [True], ids=["mtls-acl"])   # plain TCP: the partition test
def test_lockstep_paper_mission_over_three_hosts_equals_simulate(tmp_path, hosts, secure):
    made, launches = hosts
    runs = _start_fleet(made, launches, SCENARIOS / "paper.yaml", tmp_path, secure=secure)
    for host in ("auv1", "auv2", "topside"):
        assert runs[host].wait(300) == 0, f"{host}:\n{runs[host].log()[-3000:]}"
    for host in ("auv1", "auv2"):
        assert f"host {host}: its share of the mission is done" in runs[host].log()
    assert "router-topside" in runs["topside"].log()
    if secure:
        assert "router-auv1/zenoh.json5" in runs["auv1"].log() and "tls/" in runs["auv1"].log()
    metrics = __import__("json").loads((tmp_path / "topside" / "metrics.json").read_text())
    metrics.pop("run", None)            # the launcher's run-health section (not a simulate key)
    _assert_close(_simulate(SCENARIOS / "paper.yaml", tmp_path), metrics)


_WATCH = """
import sys, time, zenoh
from cpf.zbus import client_config
with zenoh.open(client_config([sys.argv[1]])) as s:
    def on(sample):
        print(("up " if sample.kind == zenoh.SampleKind.PUT else "gone ") + str(sample.key_expr),
              flush=True)
    sub = s.liveliness().declare_subscriber(sys.argv[2], on, history=True)
    sys.stdin.read()          # until the test closes our stdin
"""


def test_realtime_partition_of_one_host_and_rejoin(tmp_path, hosts):
    """auv1's link to topside goes down mid-run, then comes back: topside sees agent 1's
    liveliness go, vehicles 2 and 3 keep coordinating without it, agent 1 rejoins and the fleet
    reconverges."""
    import json
    import select
    import time

    made, launches = hosts
    sc = write_scenario(tmp_path, "paper_noloss", "partition", duration_s=400,
                        rates={"state_hz": 20})
    runs = _start_fleet(made, launches, sc, tmp_path, "--clock", "realtime", "--time-scale", "10")
    for host in runs:
        deadline = time.monotonic() + 90
        while "all " not in runs[host].log() or "services up" not in runs[host].log():
            assert runs[host].proc.poll() is None and time.monotonic() < deadline, runs[host].log()[-3000:]
            time.sleep(0.1)
    fleet = "partition"
    watcher = subprocess.Popen(
        ["ip", "netns", "exec", made.ns["topside"], sys.executable, "-c", _WATCH,
         f"tcp/127.0.0.1:{PORT}", f"cpf/{fleet}/alive/agent/1"],
        cwd=ROOT, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    seen: list[tuple[float, str]] = []

    def watch_until(word: str, timeout_s: float) -> float:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if select.select([watcher.stdout], [], [], 0.2)[0]:
                line = watcher.stdout.readline().strip()
                seen.append((time.monotonic(), line))
                if line.startswith(word):
                    return time.monotonic()
        pytest.fail(f"topside never saw agent 1 {word!r}; seen {seen}")

    try:
        watch_until("up", 20)
        time.sleep(5.0)                                   # 50 s of mission, coordinated
        made.set_link("auv1", False)
        t_down = time.monotonic()
        watch_until("gone", 25)                           # within Zenoh's lease
        time.sleep(3.0)
        made.set_link("auv1", True)
        t_up = time.monotonic()
        watch_until("up", 30)                             # agent 1 rejoins
        for host in ("auv1", "auv2", "topside"):
            code = runs[host].wait(120)
            # the recorder's host: vehicle 1's telemetry has the partition's gap, so the series
            # stops there and the launcher says the run is degraded (exit 4), as it should
            degraded = code == 4 and "run DEGRADED" in runs[host].log() and "planned ticks" in runs[host].log()
            assert code == 0 or (host == "topside" and degraded), f"{host}:\n{runs[host].log()[-3000:]}"
    finally:
        watcher.stdin.close()
        watcher.kill()
        watcher.wait(5)
        watcher.stdout.close()
    metrics = json.loads((tmp_path / "topside" / "metrics.json").read_text())
    assert metrics["coordination_error"] < 1e-2, metrics["coordination_error"]
    from ground_station.recording import read_recording
    rec = read_recording(tmp_path / "topside" / "run.mcap")
    tel = {v: rec.messages[f"cpf/{fleet}/v/{v}/telemetry"] for v in (1, 2, 3)}
    K = 400 * 10
    assert len(tel[2]) == len(tel[3]) == K             # 2 and 3 ran the whole mission
    # once coordinated (t > 30 s), while cut off vehicle 2 did not hear vehicle 1 and stayed
    # with vehicle 3
    cut = [m for m in tel[2] if m["k"] >= 300 and 1 not in m["heard"]]
    assert len(cut) > 50, "vehicle 2 never lost vehicle 1"
    gamma3 = {m["k"]: m["gamma"] for m in tel[3]}
    assert max(abs(m["gamma"] - gamma3[m["k"]]) for m in cut) < 1e-2
    # the recorder lost vehicle 1's telemetry while it was cut off, then had it again
    ks1 = [m["k"] for m in tel[1]]
    assert len(ks1) < K and max(ks1) >= K - 10
    # and vehicle 2 hears it again (while cut off: never). Not every tick: across the hosts'
    # clocks and a loaded machine's jitter, a packet can be a tick early or late for a tick
    # (a run on this 2-core VM heard it in 144 of the last 200)
    last = tel[2][-200:]
    assert sum(1 in m["heard"] for m in last) > 0.5 * len(last)
    assert t_up > t_down
