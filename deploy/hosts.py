"""A fleet over several hosts: which service runs where, and a Zenoh router per host.

A hosts file (YAML) says, per host, where its router listens, which other routers it connects
to, and which services of ``deploy.services`` run there::

    hosts:
      topside:
        listen: [tcp/127.0.0.1:7447, tcp/10.0.0.3:7447]   # the first: where its own clients connect
        services: [netem, recorder, plant-3, agent-3]
      auv1:
        listen: [tcp/127.0.0.1:7447, tcp/10.0.0.1:7447]
        connect: [tcp/10.0.0.3:7447]                     # the other routers it links to
        services: [plant-1, agent-1]

Every service of the mission is on exactly one host; each host runs its own router
(``router-<host>``, a Zenoh router listening on ``listen`` and connecting to ``connect``) and its
services as clients of it. The scale path is Zenoh's own routing between routers.
``cpf launch SCENARIO --hosts FILE --host NAME`` starts one host's share.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import yaml

from cpf.errors import ConfigError
from deploy.services import Service

HOST_KEYS = {"listen", "connect", "services"}


@dataclass(frozen=True)
class Host:
    name: str
    listen: tuple[str, ...]
    connect: tuple[str, ...]
    services: tuple[str, ...]

    @property
    def local_endpoint(self) -> str:
        """Where this host's clients connect (the router's first listen endpoint)."""
        return self.listen[0].replace("0.0.0.0", "127.0.0.1")


class HostsError(ConfigError):
    """The hosts file is invalid (the message names the host and key)."""


def _endpoints(value, where: str) -> tuple[str, ...]:
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list) or not all(isinstance(e, str) and "/" in e for e in value):
        raise HostsError(f"{where}: expected a list of Zenoh endpoints such as tcp/10.0.0.1:7447")
    return tuple(value)


def load_hosts(path: str | Path, services: Sequence[Service]) -> dict[str, Host]:
    """The hosts of the file, checked against the mission's services (each on one host)."""
    try:
        data = yaml.safe_load(Path(path).read_text())
    except OSError as exc:
        raise HostsError(f"hosts file {path}: cannot read ({exc.strerror})") from None
    except yaml.YAMLError as exc:
        raise HostsError(f"hosts file {path}: not YAML ({exc})") from None
    if not isinstance(data, dict) or set(data) != {"hosts"} or not isinstance(data["hosts"], dict):
        raise HostsError(f"hosts file {path}: expected one key 'hosts' mapping host names to hosts")
    names = {s.name for s in services if s.role != "router"}
    placed: dict[str, str] = {}
    hosts = {}
    for name, spec in data["hosts"].items():
        where = f"hosts file {path}: hosts.{name}"
        if not isinstance(spec, dict):
            raise HostsError(f"{where}: expected a mapping with {sorted(HOST_KEYS)}")
        unknown = set(spec) - HOST_KEYS
        if unknown:
            raise HostsError(f"{where}: unknown key(s) {sorted(unknown)}; valid: {sorted(HOST_KEYS)}")
        if "listen" not in spec:
            raise HostsError(f"{where}.listen: required")
        svc = spec.get("services", [])
        if not isinstance(svc, list) or not all(isinstance(s, str) for s in svc):
            raise HostsError(f"{where}.services: expected a list of service names")
        for s in svc:
            if s not in names:
                raise HostsError(f"{where}.services: {s!r} is not a service of this mission "
                                 f"(services: {', '.join(sorted(names))})")
            if s in placed:
                raise HostsError(f"{where}.services: {s!r} is already on host {placed[s]!r}")
            placed[s] = str(name)
        hosts[str(name)] = Host(str(name), _endpoints(spec["listen"], f"{where}.listen"),
                                _endpoints(spec.get("connect", []), f"{where}.connect"),
                                tuple(svc))
    missing = sorted(names - set(placed))
    if missing:
        raise HostsError(f"hosts file {path}: no host runs {', '.join(missing)}")
    return hosts


def host_services(services: Sequence[Service], hosts: dict[str, Host], host: str) -> list[Service]:
    """The share of ``host``: its router (``router-<host>``, listening and connecting as the
    file says) first, then its services in mission order."""
    if host not in hosts:
        raise HostsError(f"--host {host!r}: not in the hosts file (hosts: {', '.join(hosts)})")
    h = hosts[host]
    out = []
    for s in services:
        if s.role == "router":
            argv = ["router"]
            for e in h.listen:
                argv += ["--listen", e]
            for e in h.connect:
                argv += ["--connect", e]
            if "--rt-priority" in s.argv:                     # lockstep's tick chain
                argv += s.argv[s.argv.index("--rt-priority"):][:2]
            out.append(replace(s, name=f"router-{host}", argv=tuple(argv)))
        elif s.name in h.services:
            out.append(s)
    return out
