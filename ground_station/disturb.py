"""``cpf gs disturb VEHICLE TYPE [KEY=VALUE ...]``: apply a disturbance to a running vehicle's
plant, live (a current, a thrust loss, a push; the keys of a ``disturbances:`` entry of the
scenario). It starts at the plant's mission time when it arrives unless ``start_s``/``t_s``
says otherwise; ``duration_s=`` gives it an end. It is published on ``v/<id>/disturb``, so the
recording (and the report's event log) has it.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Iterable

import zenoh

from cpf import keys
from cpf.errors import ConfigError
from cpf.refusal import acl_denial
from cpf.scenario import parse_disturbance
from cpf.zbus import file_endpoints
from ground_station.links import DISCOVERY_TIMEOUT_S, parse_params
from ground_station.status import FleetNotRunning, discover_fleet, no_fleet_message, open_session


def build_disturbance(vehicle: int, kind: str, params: Iterable[str]) -> dict:
    """The message of one ``cpf gs disturb`` (checked as the plant will check it)."""
    raw = {"type": kind, **parse_params(params)}
    if kind == "current":
        raw.setdefault("vehicles", [vehicle])
    elif kind in ("thrust_loss", "push"):
        raw.setdefault("vehicle", vehicle)
    parse_disturbance(raw, 0.0, source=f"gs disturb {kind}")
    return raw


def disturb_command(fleet: str | None, vehicle: int, kind: str, params: Iterable[str], *,
                    connect: Iterable[str] | None, zenoh_config: str | None = None) -> int:
    """0 once published; 2 with one line on stderr on a bad disturbance or no fleet.
    ``zenoh_config``: a Zenoh configuration file (its endpoints unless ``connect`` names some)."""
    def fail(msg: str) -> int:
        print(f"cpf: {msg}", file=sys.stderr, flush=True)
        return 2

    try:
        message = build_disturbance(vehicle, kind, params)
    except (ConfigError, ValueError) as exc:
        return fail(f"error: {exc}")
    connect = list(connect or file_endpoints(zenoh_config)) or None
    try:
        with open_session(connect, zenoh_config) as session:
            name = fleet or discover_fleet(session, connect, DISCOVERY_TIMEOUT_S)
            plant = keys.alive(name, "plant", vehicle)
            if not any(True for _ in session.liveliness().get(plant, timeout=2.0)):
                return fail(acl_denial(zenoh_config, "liveliness_query", plant)
                            or f"no plant {vehicle} is running in fleet {name!r}")
            denied = acl_denial(zenoh_config, "put", keys.disturb(name, vehicle))
            if denied:               # the router would drop it without a word
                return fail(denied)
            session.put(keys.disturb(name, vehicle), json.dumps(message).encode(),
                        congestion_control=zenoh.CongestionControl.BLOCK)
    except FleetNotRunning as exc:
        return fail(no_fleet_message(fleet, connect, exc, zenoh_config))
    print(f"disturbance sent to plant {vehicle} of fleet {name!r}: {json.dumps(message)}")
    return 0
