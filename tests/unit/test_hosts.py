"""The hosts file of a multi-host fleet: every service on exactly one host, a router per host."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from cpf.scenario import load_scenario
from deploy.hosts import HostsError, host_services, load_hosts
from deploy.secure_configs import secure_init
from deploy.services import mission_services

PAPER = Path(__file__).resolve().parents[2] / "deploy" / "scenarios" / "paper.yaml"
GOOD = {"hosts": {
    "topside": {"listen": ["tls/127.0.0.1:7447", "tls/10.9.0.3:7447"],
                "services": ["netem", "recorder", "plant-3", "agent-3"]},
    "auv1": {"listen": ["tls/127.0.0.1:7447", "tls/10.9.0.1:7447"],
             "connect": ["tls/10.9.0.3:7447"], "services": ["plant-1", "agent-1"]},
    "auv2": {"listen": ["tls/127.0.0.1:7447"], "connect": ["tls/10.9.0.3:7447"],
             "services": ["plant-2", "agent-2"]}}}


def _services():
    return mission_services(PAPER, load_scenario(PAPER), out_dir="out")


def _write(tmp_path: Path, data) -> Path:
    p = tmp_path / "hosts.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


def test_each_host_gets_its_router_and_its_services(tmp_path):
    hosts = load_hosts(_write(tmp_path, GOOD), _services())
    share = host_services(_services(), hosts, "auv1")
    assert [s.name for s in share] == ["router-auv1", "plant-1", "agent-1"]
    assert share[0].argv == ("router", "--listen", "tls/127.0.0.1:7447", "--listen",
                             "tls/10.9.0.1:7447", "--connect", "tls/10.9.0.3:7447")
    assert hosts["auv1"].local_endpoint == "tls/127.0.0.1:7447"
    assert [s.name for s in host_services(_services(), hosts, "topside")] == \
        ["router-topside", "netem", "recorder", "plant-3", "agent-3"]


@pytest.mark.parametrize("mutate, needle", [
    (lambda d: d["hosts"]["auv2"]["services"].remove("agent-2"), "no host runs agent-2"),
    (lambda d: d["hosts"]["auv2"]["services"].append("agent-1"), "already on host 'auv1'"),
    (lambda d: d["hosts"]["auv2"]["services"].append("agent-9"), "not a service"),
    (lambda d: d["hosts"]["auv2"].update(lisen=[]), "unknown key"),
    (lambda d: d["hosts"]["auv2"].pop("listen"), "listen: required"),
    (lambda d: d["hosts"]["auv2"].update(connect=[7447]), "endpoints"),
])
def test_bad_hosts_files_name_the_host_and_key(tmp_path, mutate, needle):
    data = json.loads(json.dumps(GOOD))
    mutate(data)
    with pytest.raises(HostsError, match=needle):
        load_hosts(_write(tmp_path, data), _services())
    with pytest.raises(HostsError, match="--host 'nope'"):
        host_services(_services(), load_hosts(_write(tmp_path, GOOD), _services()), "nope")


def test_secure_init_with_hosts_makes_a_router_identity_per_host(tmp_path):
    from cpf import pki
    from cryptography import x509

    m = secure_init(tmp_path / "pki", PAPER, hosts_file=_write(tmp_path, GOOD))
    for h in ("topside", "auv1", "auv2"):
        assert m["services"][f"router-{h}"]["role"] == "router"
    cfg = json.loads((tmp_path / "pki" / "router-auv1" / "zenoh.json5").read_text())
    assert cfg["listen"]["endpoints"] == GOOD["hosts"]["auv1"]["listen"]
    assert cfg["connect"]["endpoints"] == ["tls/10.9.0.3:7447"]
    subjects = {s["id"] for s in cfg["access_control"]["subjects"]}
    assert {"router-topside", "router-auv1", "router-auv2", "agent-1"} <= subjects
    san = pki.load_cert(tmp_path / "pki" / "router-topside" / "cert.pem").extensions \
        .get_extension_for_class(x509.SubjectAlternativeName).value
    assert {str(a) for a in san.get_values_for_type(x509.IPAddress)} == {"127.0.0.1", "10.9.0.3"}
    bad = json.loads(json.dumps(GOOD))
    bad["hosts"]["auv1"]["connect"] = ["tcp/10.9.0.3:7447"]
    with pytest.raises(ValueError, match="tls/"):
        secure_init(tmp_path / "pki2", PAPER, hosts_file=_write(tmp_path, bad))
