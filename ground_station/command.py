"""``cpf gs abort|hold|resume [VEHICLES]``: the operator's command to the agents (issue 25 item
10; what each does: ``vehicle_agent.operator``). Sent to each named vehicle's agent (none named:
every agent that is alive) on ``v/<id>/operator``, then the acknowledgements awaited: each
agent answers with a ``VehicleEvent`` of the command's name, at the tick it took it.
"""

from __future__ import annotations

import sys
import threading
from collections.abc import Iterable

import zenoh

from cpf import jsonmsg, keys
from cpf.refusal import acl_denial
from cpf.wire import OPERATOR_OPS, OperatorCommand, VehicleEvent
from cpf.zbus import file_endpoints
from ground_station.links import DISCOVERY_TIMEOUT_S
from ground_station.status import (FleetNotRunning, alive_tokens, discover_fleet, no_fleet_message,
                                   open_session)
from ground_station.status.model import role_id

ACK_TIMEOUT_S = 10.0     # wall time for every acknowledgement [s]


def operator_command(fleet: str | None, op: str, vehicles: Iterable[int] = (), *,
                     connect: Iterable[str] | None, zenoh_config: str | None = None,
                     ack_timeout_s: float = ACK_TIMEOUT_S) -> int:
    """0 when every agent commanded acknowledged (one line each on stdout); 2 with one line on
    stderr on a bad command, no fleet, or a vehicle without an agent; 1 when an agent did not
    acknowledge within ack_timeout_s."""
    def fail(msg: str, code: int = 2) -> int:
        print(f"cpf: {msg}", file=sys.stderr, flush=True)
        return code

    if op not in OPERATOR_OPS:
        return fail(f"error: {op!r}: expected one of {', '.join(OPERATOR_OPS)}")
    wanted = sorted(set(vehicles))
    connect = list(connect or file_endpoints(zenoh_config)) or None
    try:
        with open_session(connect, zenoh_config) as session:
            name = fleet or discover_fleet(session, connect, DISCOVERY_TIMEOUT_S)
            for v in wanted:         # secure mode: only the ground station's identity may
                denied = acl_denial(zenoh_config, "put", keys.operator(name, v))
                if denied:           # (the router would drop it without a word)
                    return fail(denied)
            agents = sorted(v for t in alive_tokens(session, keys.alive(name, "agent", "*"), 2.0)
                            if (v := role_id(t, name, "agent")) is not None)
            missing = [v for v in wanted if v not in agents]
            if missing or not agents:
                return fail(f"{op}: no agent of vehicle {', '.join(map(str, missing))} is running "
                            f"in fleet {name!r} (agents: {', '.join(map(str, agents)) or 'none'})"
                            if missing else f"{op}: no agent is running in fleet {name!r}")
            targets = wanted or agents
            for v in targets if not wanted else ():
                denied = acl_denial(zenoh_config, "put", keys.operator(name, v))
                if denied:
                    return fail(denied)
            acks: dict[int, VehicleEvent] = {}
            done = threading.Event()
            decoder = jsonmsg.JsonDecoder(VehicleEvent)
            lock = threading.Lock()

            def on_event(sample: zenoh.Sample) -> None:
                ev = decoder.decode(sample.payload.to_bytes())
                with lock:
                    if ev is not None and ev.event == op and ev.vehicle in targets:
                        acks.setdefault(ev.vehicle, ev)
                        if len(acks) == len(targets):
                            done.set()

            subs = [session.declare_subscriber(keys.events(name, v), on_event) for v in targets]
            try:
                payload = jsonmsg.encode(OperatorCommand(op=op))
                for v in targets:
                    session.put(keys.operator(name, v), payload,
                                congestion_control=zenoh.CongestionControl.BLOCK)
                done.wait(ack_timeout_s)
            finally:
                for s in subs:
                    s.undeclare()
    except FleetNotRunning as exc:
        return fail(no_fleet_message(fleet, connect, exc, zenoh_config))
    with lock:
        got = dict(acks)
    for v in targets:
        if v in got:
            print(f"vehicle {v}: {op} acknowledged at t = {got[v].t_s:.4g} s ({got[v].what})",
                  flush=True)
    silent = [v for v in targets if v not in got]
    if silent:
        return fail(f"{op}: no acknowledgement from the agent of vehicle "
                    f"{', '.join(map(str, silent))} within {ack_timeout_s:g} s", 1)
    return 0
