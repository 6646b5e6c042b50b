"""``cpf gs status``: one snapshot (a table, or JSON), or a live table until the mission is over."""

from __future__ import annotations

import json
import sys
import threading
from collections.abc import Iterable

from cpf.clock import MONOTONIC
from cpf.zbus import file_endpoints
from ground_station.status.model import FleetStatus
from ground_station.alarms import AlarmRules
from ground_station.status.session import (FleetNotRunning, discover_fleet, no_fleet_message,
                                           no_tokens, open_session)
from ground_station.status.watch import FleetWatch


def fleet_status(fleet: str | None, *, connect: Iterable[str] | None, listen_s: float = 1.0,
                 zenoh_config: str | None = None,
                 alarm_rules: AlarmRules | None = None) -> FleetStatus:
    """A snapshot of a running fleet (None: the only one running). FleetNotRunning if there is
    no router at the endpoint or no liveliness token of the fleet within listen_s. Alarms:
    ``alarm_rules``, else the recorder's."""
    with open_session(connect, zenoh_config) as session:
        name = fleet or discover_fleet(session, connect, listen_s)
        watch = FleetWatch(session, name, connect, alarm_rules)
        try:
            watch.listen(listen_s)
            if not watch.tokens():
                raise no_tokens(name)
            return watch.snapshot()
        finally:
            watch.close()


# ---- the command ------------------------------------------------------------------------

def status(fleet: str | None, *, connect: Iterable[str] | None, once: bool, as_json: bool,
           refresh_s: float = 0.5, stop: threading.Event | None = None, console=None,
           listen_s: float = 1.0, zenoh_config: str | None = None,
           alarm_rules: AlarmRules | None = None) -> int:
    """``cpf gs status``: one snapshot (``once``: a table, or JSON with ``as_json``), or a live
    table refreshed every refresh_s until ``stop`` is set. 0, or 2 with one line on stderr when
    no fleet is running (or, fleet None, when several are)."""
    from rich.console import Console

    console = console or Console()
    stop = stop or threading.Event()
    connect = list(connect or file_endpoints(zenoh_config)) or None
    try:
        if once:
            snap = fleet_status(fleet, connect=connect, listen_s=listen_s, zenoh_config=zenoh_config,
                                alarm_rules=alarm_rules)
            if as_json:
                console.out(json.dumps(snap.to_dict(), indent=2), highlight=False)
            else:
                console.print(snap.renderable())
            return 0
        return _live(fleet, connect, as_json, refresh_s, stop, console, listen_s, zenoh_config,
                     alarm_rules)
    except FleetNotRunning as exc:
        message = no_fleet_message(fleet, connect, exc, zenoh_config)
        if as_json:          # a JSON consumer gets JSON, whatever happened
            console.out(json.dumps({"fleet": fleet, "running": False, "error": message}), highlight=False)
        print(f"cpf: {message}", file=sys.stderr, flush=True)
        return 2
    except ValueError as exc:
        print(f"cpf: error: {exc}", file=sys.stderr, flush=True)
        return 2


def _live(fleet, connect, as_json, refresh_s, stop, console, listen_s, zenoh_config=None,
          alarm_rules=None) -> int:
    from rich.live import Live

    with open_session(connect, zenoh_config) as session:
        name = fleet or discover_fleet(session, connect, listen_s)
        watch = FleetWatch(session, name, connect, alarm_rules)
        try:
            deadline = MONOTONIC.now() + listen_s
            watch.listen(min(listen_s, max(refresh_s, 0.1)))
            while not watch.tokens() and not stop.is_set() and MONOTONIC.now() < deadline:
                watch.listen(min(refresh_s, max(0.0, deadline - MONOTONIC.now())))
            if not watch.tokens():
                raise no_tokens(name)
            if as_json:          # a JSON line per refresh (for piping)
                while not stop.is_set():
                    snap = watch.snapshot()
                    console.out(json.dumps(snap.to_dict()), highlight=False)
                    if snap.mission_over:
                        return 0
                    watch.listen(refresh_s)
                return 0
            with Live(watch.snapshot().renderable(), console=console, auto_refresh=False) as live:
                while not stop.is_set():
                    watch.listen(refresh_s)
                    snap = watch.snapshot()
                    live.update(snap.renderable(), refresh=True)
                    if snap.mission_over:
                        break
            if not stop.is_set():
                console.print("mission over: every agent has ended the mission", highlight=False)
            return 0
        finally:
            watch.close()
