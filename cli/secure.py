"""``cpf secure init``: mutual TLS and access control for a fleet (Zenoh's own)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from cli.app import command, subgroup

secure_app = subgroup("secure", "Mutual TLS and access control for a fleet (Zenoh's own).")


@command(secure_app, "init")
def secure_init(
    directory: Path = typer.Argument(..., metavar="DIR", help="output directory (certificates, keys, Zenoh configurations)"),
    scenario: Path = typer.Option(..., "--scenario", help="the mission whose services get an identity"),
    listen: str = typer.Option("tls/127.0.0.1:7447", "--listen", help="the router's TLS endpoint"),
    router_host: Optional[list[str]] = typer.Option(
        None, "--router-host", help="another address or name the router is reached at (its certificate names it)"),
    force: bool = typer.Option(False, "--force", help="replace a CA already in DIR (and every key)"),
    hosts: Optional[Path] = typer.Option(None, "--hosts", help="hosts file: also a router identity per host (router-<host>)"),
    paths_root: Optional[str] = typer.Option(
        None, "--paths-root", help="configs name the files under this folder (where DIR is mounted, e.g. /run/cpf-secure in containers)"),
    plant: str = typer.Option("zenoh", "--plant", help="zenoh | mavlink: for `cpf launch --plant mavlink` the agents may relay their vehicle's state, and each vehicle gets a MAVLink signing key"),
    ca_dir: Optional[Path] = typer.Option(
        None, "--ca-dir", help="keep the CA's key here, outside DIR (a CA already there signs instead of a new one); without it the key is not kept"),
) -> None:
    """A CA, a certificate and key per service (CN = service name) and a Zenoh configuration
    per service: TLS only, mutual TLS, and for the router an access-control policy that denies
    by default and grants each service exactly its keys."""
    from cpf.checks import check_out_dir
    from deploy.secure_configs import secure_init as init

    check_out_dir(directory, "DIR")
    manifest = init(directory, scenario, listen=listen, router_hosts=tuple(router_host or ()),
                    force=force, hosts_file=hosts, paths_root=paths_root, plant=plant, ca_dir=ca_dir)
    names = list(manifest["services"])
    typer.echo(f"fleet {manifest['fleet']}: CA and {len(names)} identities ({', '.join(names)}); "
               f"router on {manifest['listen']}")
    typer.echo(f"wrote {Path(directory).resolve()}/ (manifest.json, ca.pem, <service>/cert.pem, "
               f"key.pem, zenoh.json5); the CA key "
               + (f"in {Path(ca_dir).resolve()}/ca-key.pem: keep it off the fleet" if ca_dir
                  else "was not kept (--ca-dir CADIR keeps it, to issue more)"))

