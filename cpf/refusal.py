"""Why a secure router said no, in words that name the right thing (issue 25 item 6).

Zenoh tells a client only "Unable to connect" when the router refuses its TLS link, and
nothing at all when its access control drops a message (the router logs both). Without these
checks every refusal reads "no router there" or "no liveliness token". Two questions, each
answered from what the client itself holds:

``link_refusal(cfg, endpoints)``: after ``zenoh.open`` failed. If something accepts TCP at a
``tls/`` endpoint, a router is there and refused the link: the client has no certificate, or
one the CA it trusts did not issue (another fleet's), or the handshake failed otherwise. None
when nothing listens (then it really is "no router there").

``acl_denial(config_file, message, key)``: the client's identity (its certificate's common
name) and the router's ACL of the same ``cpf secure init`` directory (``../router*/
zenoh.json5``): "access denied for agent-1 on cpf/*/alive/** (liveliness_query)" when no rule
of that identity allows ``message`` on ``key``. None when it is allowed, or when there is no
ACL to read (not secure, or another layout): nothing is claimed then.
"""

from __future__ import annotations

import json
import socket
from collections.abc import Iterable
from pathlib import Path

import zenoh

TCP_PROBE_TIMEOUT_S = 0.5


def _get(cfg: zenoh.Config, path: str):
    try:
        return json.loads(cfg.get_json(path))
    except (zenoh.ZError, ValueError, TypeError):
        return None


def _host_port(endpoint: str) -> tuple[str, int] | None:
    try:
        _, addr = endpoint.split("/", 1)
        host, port = addr.split("#", 1)[0].rsplit(":", 1)
        return host.strip("[]"), int(port)
    except ValueError:
        return None


def _listening(host: str, port: int) -> bool:
    try:
        with socket.create_connection((host, port), timeout=TCP_PROBE_TIMEOUT_S):
            return True
    except OSError:
        return False


def _issued_by(cert_path: str, ca_path: str) -> bool | None:
    """Whether the certificate at cert_path is signed by the CA at ca_path (None: unreadable)."""
    from cpf.pki import load_cert

    try:
        cert, ca = load_cert(cert_path), load_cert(ca_path)
    except (OSError, ValueError, TypeError):
        return None
    try:
        cert.verify_directly_issued_by(ca)
    except Exception:            # another issuer (ValueError), a bad signature (InvalidSignature)
        return False
    return True


def _common_name(cert_path: str) -> str | None:
    from cpf.pki import common_name_of

    try:
        return common_name_of(cert_path)
    except (OSError, ValueError, IndexError):
        return None


def link_refusal(cfg: zenoh.Config, endpoints: Iterable[str]) -> str | None:
    """Why a router that is there refused the TLS link (None: nothing listens, or not TLS)."""
    for ep in endpoints:
        hp = _host_port(ep)
        if not ep.startswith("tls/") or hp is None or not _listening(*hp):
            continue
        tls = _get(cfg, "transport/link/tls") or {}
        cert, key = tls.get("connect_certificate"), tls.get("connect_private_key")
        ca = tls.get("root_ca_certificate")
        if not cert or not key:
            return (f"refused by the router at {ep}: certificate: none configured "
                    f"(transport/link/tls/connect_certificate and connect_private_key); "
                    f"the fleet's routers take only clients with a certificate of the fleet's CA")
        name = _common_name(cert) or cert
        if ca and _issued_by(cert, ca) is False:
            return (f"refused by the router at {ep}: certificate {name!r} ({cert}) is not issued "
                    f"by the CA this client trusts ({ca}): another fleet's certificate?")
        return (f"refused by the router at {ep}: the TLS handshake failed with certificate "
                f"{name!r} ({cert})")
    return None


def _router_acl(config_file: str) -> tuple[dict, Path] | None:
    for path in sorted(Path(config_file).resolve().parent.parent.glob("router*/zenoh.json5")):
        try:
            acl = json.loads(path.read_text()).get("access_control")
        except (OSError, ValueError, AttributeError):
            continue
        if isinstance(acl, dict) and acl.get("enabled"):
            return acl, path
    return None


def acl_denial(config_file: str | None, message: str, key: str) -> str | None:
    """"access denied for <identity> on <key> (<message>)" if the router's ACL grants the
    client's identity no ``message`` (ingress) on ``key``; None if it does or nothing can
    be told."""
    if not config_file:
        return None
    try:
        tls = _get(zenoh.Config.from_file(config_file), "transport/link/tls") or {}
    except zenoh.ZError:
        return None
    cert = tls.get("connect_certificate")
    found = _router_acl(config_file)
    name = _common_name(cert) if cert else None
    if found is None or name is None:
        return None
    acl, path = found
    subjects = {s.get("id") for s in acl.get("subjects", []) if name in s.get("cert_common_names", [])}
    rule_ids = {r for p in acl.get("policies", []) if set(p.get("subjects", [])) & subjects
                for r in p.get("rules", [])}
    target = zenoh.KeyExpr(key)
    for rule in acl.get("rules", []):
        if (rule.get("id") in rule_ids and rule.get("permission") == "allow"
                and message in rule.get("messages", []) and "ingress" in rule.get("flows", [])
                and any(zenoh.KeyExpr(k).includes(target) for k in rule.get("key_exprs", []))):
            return None
    return (f"access denied for {name} on {key} ({message}: the router's ACL, {path}, "
            f"grants {name} none there)")
