"""``cpf gs links show|down I-J|up I-J|set MODEL [KEY=VALUE ...]|partition 1,2/3|heal``.

Builds the JSON request of netem's link-control queryable ``cpf/<fleet>/ctl/links``
(netem.control.LinkControl), sends it with a Zenoh get and prints the reply: the link model,
the edges cut by control and netem's packet counts. netem records every change it applies as a
``control`` event on ``cpf/<fleet>/net/links`` (so the recording has it).

    show                    {"op": "show"}
    down 1-2 / up 1-2       {"op": "down", "edge": [1, 2]}
    partition 1,2/3         {"op": "partition", "groups": [[1, 2], [3]]}   (cuts every edge
                            between groups)
    heal                    {"op": "heal"}                                   (restores every cut)
    set periodic period_s=10 down_fraction=0.5
                            {"op": "set", "model": {"model": "periodic", "period_s": 10,
                                                    "down_fraction": 0.5}}
Values are read as JSON (10 -> int, 0.5 -> float, true, [..], {..}); anything else is a string.
"""

from __future__ import annotations

import json
import re
import sys
from collections.abc import Iterable

from cpf import keys
from cpf.scenario import parse_link
from cpf.zbus import file_endpoints
from cpf.refusal import acl_denial
from ground_station.status import (FleetNotRunning, ask_links, discover_fleet, endpoints,
                                   no_fleet_message, open_session)

OPS = ("show", "down", "up", "set", "partition", "heal")
QUERY_TIMEOUT_S = 3.0
DISCOVERY_TIMEOUT_S = 1.0
_EDGE = re.compile(r"^\s*(\d+)\s*-\s*(\d+)\s*$")


def parse_edge(text: str | None) -> list[int]:
    """``"1-2"`` -> [1, 2]; ValueError on anything else."""
    m = _EDGE.match(text or "")
    if not m:
        raise ValueError(f"bad edge {text!r}: expected I-J with vehicle ids, e.g. 1-2")
    i, j = int(m[1]), int(m[2])
    if i == j:
        raise ValueError(f"bad edge {text!r}: a vehicle has no edge to itself")
    return [i, j]


def parse_groups(text: str | None) -> list[list[int]]:
    """``"1,2/3"`` -> [[1, 2], [3]]; ValueError on anything else."""
    try:
        groups = [[int(v) for v in g.split(",")] for g in (text or "").split("/")]
    except ValueError:
        groups = []
    if len(groups) < 2 or any(not g for g in groups):
        raise ValueError(f"bad partition {text!r}: expected groups of vehicle ids, e.g. 1,2/3")
    flat = [v for g in groups for v in g]
    if len(set(flat)) != len(flat):
        raise ValueError(f"bad partition {text!r}: a vehicle is in two groups")
    return groups


def parse_value(text: str):
    try:
        return json.loads(text)
    except ValueError:
        return text


def parse_params(params: Iterable[str]) -> dict:
    """``["period_s=10", "down_fraction=0.5"]`` -> {"period_s": 10, "down_fraction": 0.5}."""
    out = {}
    for item in params:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"bad model parameter {item!r}: expected KEY=VALUE")
        out[key.strip()] = parse_value(value.strip())
    return out


def build_request(op: str, *, edge: str | None = None, model: str | None = None,
                  params: Iterable[str] = (), groups: str | None = None) -> dict:
    """The ctl/links request of one ``cpf gs links`` command; ValueError on bad syntax."""
    if op not in OPS:
        raise ValueError(f"unknown links command {op!r} (one of {', '.join(OPS)})")
    if op in ("down", "up"):
        return {"op": op, "edge": parse_edge(edge)}
    if op == "partition":
        return {"op": op, "groups": parse_groups(groups)}
    if op == "set":
        if not model:
            raise ValueError("links set: give the model (always, periodic, bernoulli, "
                             "gilbert_elliott, scripted) and its KEY=VALUE parameters")
        spec = {"model": model, **parse_params(params)}
        parse_link(spec, source=f"links set {model}")       # refused here, in one line
        return {"op": op, "model": spec}
    return {"op": op}


def format_reply(reply: dict) -> str:
    """netem's reply, readably (several lines)."""
    cut = ", ".join(f"{i}-{j}" for i, j in reply.get("cut", [])) or "none"
    stats = reply.get("stats", {})
    lines = [f"{reply.get('op', '?')}: ok", str(reply.get("model", "link model unknown")),
             f"cut by control: {cut}"]
    if stats:
        lines.append("packets: " + ", ".join(f"{k} {v}" for k, v in sorted(stats.items())))
    return "\n".join(lines)


def links_command(fleet: str | None, op: str, *, connect: Iterable[str] | None, edge: str | None = None,
                  model: str | None = None, params: Iterable[str] = (), groups: str | None = None,
                  console=None, as_json: bool = False, zenoh_config: str | None = None) -> int:
    """Send one link-control request to netem and print its reply. 0 on success; 2 with one
    line on stderr on bad syntax, no fleet/netem answering, or netem refusing the request."""
    from rich.console import Console

    console = console or Console()
    connect = list(connect or file_endpoints(zenoh_config)) or None

    def fail(msg: str) -> int:
        print(f"cpf: {msg}", file=sys.stderr, flush=True)
        return 2

    try:
        request = build_request(op, edge=edge, model=model, params=params, groups=groups)
    except ValueError as exc:
        return fail(f"error: {exc}")
    try:
        with open_session(connect, zenoh_config) as session:
            name = fleet or discover_fleet(session, connect, DISCOVERY_TIMEOUT_S)
            denied = acl_denial(zenoh_config, "query", keys.ctl(name, "links"))
            if denied:
                return fail(denied)
            reply, why = ask_links(session, name, request, QUERY_TIMEOUT_S)
    except FleetNotRunning as exc:
        return fail(no_fleet_message(fleet, connect, exc, zenoh_config))
    except ValueError as exc:
        return fail(f"error: {exc}")
    if why is not None:
        return fail(f"no netem is answering for fleet {name!r} at {', '.join(endpoints(connect))} "
                    f"({keys.ctl(name, 'links')}: no reply within {QUERY_TIMEOUT_S:g} s)")
    if not reply.get("ok", False):
        why = " ".join(str(reply.get("error", "no reason given")).split())   # one line
        return fail(f"netem refused {json.dumps(request)}: {why}")
    if as_json:
        console.out(json.dumps(reply, indent=2), highlight=False)
    else:
        console.print(format_reply(reply), highlight=False, markup=False)
    return 0
