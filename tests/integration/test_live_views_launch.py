"""``cpf launch --foxglove-ws PORT --rerun-serve`` (issue 25 item 12): the launch's recorder
serves the live views, checked with real clients: a WebSocket client speaking the Foxglove
protocol (foxglove-sdk's server) receives the fleet's channels advertised, and ``rerun
download`` (Rerun's own CLI) pulls the vehicles' entities from the gRPC server."""

from __future__ import annotations

import base64
import json
import os
import socket
import struct
import subprocess
import sys
from pathlib import Path

from cpf import keys
from ground_station.foxglove_out import pose_topic

from .conftest import free_port, write_scenario

RERUN = str(Path(sys.executable).with_name("rerun"))
SUBPROTOCOL = "foxglove.sdk.v1"      # what foxglove-sdk's server accepts (its handshake refuses others)


def foxglove_advertised(port: int, want: set[str], timeout_s: float) -> set[str]:
    """Connect to a Foxglove WebSocket server on 127.0.0.1:port and read its messages until
    every topic of ``want`` has been advertised (socket.timeout after ``timeout_s`` of
    silence, EOFError if it closes first); the topics advertised."""
    with socket.create_connection(("127.0.0.1", port), timeout=timeout_s) as s:
        key = base64.b64encode(os.urandom(16)).decode()
        s.sendall((f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\n"
                   f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
                   f"Sec-WebSocket-Version: 13\r\nSec-WebSocket-Protocol: {SUBPROTOCOL}\r\n\r\n"
                   ).encode())
        buf = bytearray()

        def read(n: int) -> bytes:
            while len(buf) < n:
                chunk = s.recv(65536)
                if not chunk:
                    raise EOFError("the server closed the connection")
                buf.extend(chunk)
            out = bytes(buf[:n])
            del buf[:n]
            return out

        while b"\r\n\r\n" not in buf:
            buf.extend(s.recv(4096) or b"")
        head, _, rest = bytes(buf).partition(b"\r\n\r\n")
        assert head.startswith(b"HTTP/1.1 101"), head
        buf[:] = rest
        topics: set[str] = set()
        while not want <= topics:
            b0, b1 = read(2)             # a server's frames are not masked
            n = b1 & 0x7F
            if n == 126:
                n = struct.unpack(">H", read(2))[0]
            elif n == 127:
                n = struct.unpack(">Q", read(8))[0]
            data = read(n)
            if b0 & 0x0F == 1:           # text: a JSON control message
                msg = json.loads(data)
                if msg.get("op") == "advertise":
                    topics |= {c["topic"] for c in msg["channels"]}
        return topics


def test_a_launch_serves_foxglove_and_rerun_live(tmp_path, launch):
    sc = write_scenario(tmp_path, "paper", "live", duration_s=120)
    ws_port, rr_port = free_port(), free_port()
    run_ = launch(sc, "live", "--foxglove-ws", str(ws_port), "--rerun-serve",
                  "--rerun-port", str(rr_port))
    run_.wait_for_line(r"all \d+ services up", 90)
    fleet = keys.fleet_name("live")
    want = {pose_topic(fleet, v) for v in (1, 2, 3)} | {keys.telemetry(fleet, 1)}
    assert want <= foxglove_advertised(ws_port, want, timeout_s=60)
    download = tmp_path / "download"
    dl = subprocess.Popen([RERUN, "download", f"rerun+http://127.0.0.1:{rr_port}/proxy",
                           "-o", str(download)], stdout=subprocess.DEVNULL,
                          stderr=subprocess.DEVNULL)
    try:
        code = run_.wait(600)
        try:
            dl.wait(30)                  # its stream ends with the server
        except subprocess.TimeoutExpired:
            pass
    finally:
        if dl.poll() is None:
            dl.kill()
            dl.wait(5)
    log = run_.log()
    assert code in (0, 4), log[-3000:]
    assert f"Foxglove WebSocket server at ws://127.0.0.1:{ws_port}" in log
    files = sorted(download.glob("*.rrd"))
    assert files, "rerun download wrote nothing"
    printed = subprocess.run([RERUN, "rrd", "print", str(files[0])], capture_output=True,
                             text=True, timeout=60).stdout
    for vid in (1, 2, 3):
        assert f"world/vehicles/{vid}" in printed, printed[-2000:]


def test_a_live_view_port_in_use_is_one_line_and_exit_2(tmp_path):
    sc = write_scenario(tmp_path, "paper", "held", duration_s=10)
    with socket.socket() as held:
        held.bind(("127.0.0.1", 0))
        held.listen()
        port = held.getsockname()[1]
        done = subprocess.run([sys.executable, "-m", "cli", "launch", str(sc), "--out",
                               str(tmp_path / "held"), "--listen",
                               f"tcp/127.0.0.1:{free_port()}", "--foxglove-ws", str(port)],
                              capture_output=True, text=True, timeout=120,
                              cwd=Path(__file__).resolve().parents[2])
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and f"--foxglove-ws tcp/127.0.0.1:{port}" in lines[0], done.stderr
    assert not (tmp_path / "held" / "run.mcap").exists()
