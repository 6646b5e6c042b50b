"""Benchmarks of the distributed runtime and the recorder (real processes, real router)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from contextlib import ExitStack, contextmanager
from pathlib import Path

import numpy as np
import yaml
import zenoh

from cpf import keys
from cpf.wire import CoordinationPacket, encode_json
from cpf.zbus import client_config

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = ROOT / "deploy" / "scenarios"
PY = sys.executable


def _free_port() -> int:
    import socket
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextmanager
def _procs():
    """Child processes that are always stopped (SIGINT, then SIGKILL)."""
    started: list[subprocess.Popen] = []

    def start(*argv: str, **kw) -> subprocess.Popen:
        p = subprocess.Popen([PY, "-m", "cli", *argv], cwd=ROOT, start_new_session=True,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, **kw)
        started.append(p)
        return p

    try:
        yield start
    finally:
        for p in reversed(started):
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGINT)
        for p in reversed(started):
            try:
                p.wait(5)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()


def _scenario(tmp: Path, name: str, **overrides) -> Path:
    path = tmp / f"{name}.yaml"
    path.write_text(yaml.safe_dump({"extends": str(SCENARIOS / "paper.yaml"), "name": name, **overrides}))
    return path


RT_PRIORITY = 10     # SCHED_FIFO priority of the tick's chain in the lockstep benches


def _launch(scenario: Path, out: Path, *extra: str, secure: bool = False) -> float:
    endpoint = f"{'tls' if secure else 'tcp'}/127.0.0.1:{_free_port()}"
    if secure:      # every service with its own certificate, mTLS and access control
        from deploy.secure_configs import secure_init

        secure_init(out.parent / "pki", scenario, listen=endpoint)
        extra = (*extra, "--secure", str(out.parent / "pki"))
    t0 = time.perf_counter()
    done = subprocess.run([PY, "-m", "cli", "launch", str(scenario), "--out", str(out), "--listen",
                           endpoint, *extra], cwd=ROOT, stdout=subprocess.DEVNULL,
                          env={**os.environ, "MPLBACKEND": "Agg"})
    if done.returncode not in (0, 4):      # 4: the run degraded (overruns): what a bench measures
        raise subprocess.CalledProcessError(done.returncode, done.args)
    return time.perf_counter() - t0


def _telemetry(out: Path, fleet: str):
    from ground_station.recording import read_recording
    rec = read_recording(out / "run.mcap")
    return {t: (rec.messages[t], rec.publish_time_ns[t]) for t in rec.messages if t.endswith("/telemetry")}


def bench_lockstep(views: bool = True, secure: bool = False, rt_priority: int | None = RT_PRIORITY) -> dict:
    """The paper mission (400 s) as processes in lockstep: mission-time / wall-time
    (``secure``: with mutual TLS and access control, ``cpf launch --secure``; ``rt_priority``:
    the tick's chain under SCHED_FIFO, ``cpf launch --rt-priority``; None: the default
    scheduler)."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "out"
        rt = ("--rt-priority", str(rt_priority)) if rt_priority is not None else ()
        wall_total = _launch(SCENARIOS / "paper.yaml", out, *(() if views else ("--no-views",)),
                             *rt, secure=secure)
        tel = _telemetry(out, "paper")
        spans = [(lt[-1] - lt[0]) / 1e9 for _, lt in tel.values()]
        mission_wall = max(spans) * 4000 / 3999
        return {"wall_total_s": wall_total, "mission_wall_s": mission_wall,
                "rtf": 400.0 / mission_wall, "rtf_total": 400.0 / wall_total, "rt_priority": rt_priority}


def bench_jitter(control_hz: float, duration_s: float = 30.0, rt_priority: int | None = None) -> dict:
    """Agent loop lateness with the whole stack running in realtime at scale 1 (``rt_priority``:
    the agents under SCHED_FIFO, ``cpf launch --rt-priority``)."""
    with tempfile.TemporaryDirectory() as tmp:
        sc = _scenario(Path(tmp), f"jitter{int(control_hz)}", duration_s=duration_s,
                       rates={"control_hz": control_hz, "plant_hz": 100})
        out = Path(tmp) / "out"
        _launch(sc, out, "--clock", "realtime",
                *(("--rt-priority", str(rt_priority)) if rt_priority is not None else ()))
        late, overruns, ticks = [], 0, 0
        for msgs, _ in _telemetry(out, sc.stem).values():
            late += [m["late_ms"] for m in msgs[5:]]
            overruns += msgs[-1]["overruns"]
            ticks += len(msgs)
        late = np.array(late)
        return {"control_hz": control_hz, "p50_ms": float(np.percentile(late, 50)),
                "p99_ms": float(np.percentile(late, 99)), "max_ms": float(late.max()),
                "overrun_frac": overruns / ticks, "ticks": ticks}


def bench_latency(n: int = 2000, secure: bool = False) -> dict:
    """Coordination packet latency agent -> netem -> agent, realtime, no emulated delay
    (``secure``: mutual TLS and access control; the measuring client then holds agent 1's
    identity to send and agent 2's to receive)."""
    with tempfile.TemporaryDirectory() as tmp, _procs() as start, ExitStack() as stack:
        sc = _scenario(Path(tmp), "latency", duration_s=100000, link={"model": "always"})
        port = _free_port()
        endpoint = f"{'tls' if secure else 'tcp'}/127.0.0.1:{port}"
        env = {**os.environ, "CPF_ZENOH_CONNECT": endpoint}
        pki = Path(tmp) / "pki"
        if secure:
            from deploy.secure_configs import secure_init

            secure_init(pki, sc, listen=endpoint)
            start("router", "--config", str(pki / "router" / "zenoh.json5"))
            time.sleep(1.0)
            start("netem", str(sc), "--clock", "realtime", "--zenoh-config",
                  str(pki / "netem" / "zenoh.json5"), env=env)
        else:
            start("router", "--listen", endpoint)
            time.sleep(1.0)
            start("netem", str(sc), "--clock", "realtime", env=env)
        fleet = "latency"
        got: dict[int, float] = {}
        event = threading.Event()

        def session(identity: str):
            cfg = str(pki / identity / "zenoh.json5") if secure else None
            return stack.enter_context(zenoh.open(client_config([endpoint], cfg)))

        s = session("agent-2")
        tx = session("agent-1") if secure else s
        others = [tx, session("agent-3")] if secure else [s, s]

        def on_rx(sample):
            seq = int.from_bytes(sample.payload.to_bytes()[3:7], "little")
            got[seq] = time.perf_counter()
            event.set()
        sub = s.declare_subscriber(keys.acoustic_rx(fleet, 2, 1), on_rx)
        tokens = [who.liveliness().declare_token(keys.alive(fleet, "agent", v))
                  for who, v in ((others[0], 1), (s, 2), (others[1], 3))]
        pub = tx.declare_publisher(keys.acoustic_tx(fleet, 1))
        sent: dict[int, float] = {}
        deadline = time.monotonic() + 20
        seq = 0
        while len(got) < 5 and time.monotonic() < deadline:     # wait for netem to route
            seq += 1
            pub.put(CoordinationPacket(1, seq, 0.0, 1.0, 0.5).encode())
            time.sleep(0.05)
        for _ in range(n):
            seq += 1
            event.clear()
            sent[seq] = time.perf_counter()
            pub.put(CoordinationPacket(1, seq, 0.0, 1.0, 0.5).encode())
            event.wait(0.5)
            time.sleep(0.002)
        lat = np.array([(got[q] - sent[q]) * 1e3 for q in sent if q in got])
        for tok in tokens:
            tok.undeclare()
        sub.undeclare()
        pub.undeclare()
        return {"p50_ms": float(np.percentile(lat, 50)), "p99_ms": float(np.percentile(lat, 99)),
                "received": int(lat.size), "sent": n}


def _recorder_counts(session, fleet: str) -> int:
    from cpf.zbus import query
    replies = query(session, keys.ctl(fleet, "recorder"), b"", 3.0)
    return json.loads(replies[0])["total"] if replies else -1


def bench_recorder(n: int = 100_000, vehicles: int = 50, rate_hz: float = 50.0,
                   duration_s: float = 10.0, views: bool = True) -> dict:
    """Sustained recording rate, and a 50-vehicle fleet at 50 Hz telemetry with zero drops."""
    with tempfile.TemporaryDirectory() as tmp, _procs() as start:
        port = _free_port()
        endpoint = f"tcp/127.0.0.1:{port}"
        fleet = "bench"
        start("router", "--listen", endpoint)
        time.sleep(1.0)
        start("gs", "record", "--out", tmp, "--fleet", fleet, "--connect", endpoint,
              *(() if views else ("--no-views",)))
        with zenoh.open(client_config([endpoint])) as s:
            s.liveliness()
            watch = []
            ls = s.liveliness().declare_subscriber(keys.alive(fleet, "recorder"), lambda smp: watch.append(1), history=True)
            deadline = time.monotonic() + 30
            while not watch and time.monotonic() < deadline:
                time.sleep(0.05)
            pubs = [s.declare_publisher(keys.telemetry(fleet, v), congestion_control=zenoh.CongestionControl.BLOCK)
                    for v in range(1, vehicles + 1)]
            msg = encode_json({"vehicle": 1, "k": 0, "t_s": 0.0, "gamma": 80.0, "gamma_dot": 0.5,
                               "z": 0.0, "p_ned_m": [1.0, 2.0, 3.0], "e_norm_m": 2.36, "heard": [2]})
            base = _recorder_counts(s, fleet)
            t0 = time.perf_counter()
            for i in range(n):
                pubs[i % vehicles].put(msg)
            t_pub = time.perf_counter() - t0
            total = base
            while True:
                time.sleep(0.2)
                now = _recorder_counts(s, fleet)
                if now == total:
                    break
                total = now
            t_rec = time.perf_counter() - t0 - 0.2
            burst_recorded = total - base
            # the fleet: vehicles x rate_hz telemetry, paced
            base = total
            period = 1.0 / rate_hz
            k = 0
            t_start = time.perf_counter()
            while k * period < duration_s:
                target = t_start + k * period
                while time.perf_counter() < target:
                    time.sleep(0.0005)
                for pub in pubs:
                    pub.put(msg)
                k += 1
            fleet_sent = k * vehicles
            time.sleep(1.0)
            fleet_recorded = _recorder_counts(s, fleet) - base
            for pub in pubs:
                pub.undeclare()
            ls.undeclare()
        return {"burst_sent": n, "burst_recorded": burst_recorded, "publish_rate": n / t_pub,
                "record_rate": burst_recorded / t_rec, "fleet_sent": fleet_sent,
                "fleet_recorded": fleet_recorded, "vehicles": vehicles, "rate_hz": rate_hz}


if __name__ == "__main__":
    which = sys.argv[1] if len(sys.argv) > 1 else "all"
    fns = {"lockstep": bench_lockstep, "lockstep_noviews": lambda: bench_lockstep(False),
           "lockstep_cfs": lambda: bench_lockstep(rt_priority=None),
           "lockstep_secure": lambda: bench_lockstep(False, secure=True), "latency": bench_latency, "recorder": bench_recorder,
           "recorder_noviews": lambda: bench_recorder(views=False), "jitter10": lambda: bench_jitter(10.0), "jitter50": lambda: bench_jitter(50.0),
           "jitter50_rt": lambda: bench_jitter(50.0, rt_priority=10)}
    for name, fn in fns.items():
        if which in ("all", name):
            print(name, json.dumps(fn(), indent=1), flush=True)
