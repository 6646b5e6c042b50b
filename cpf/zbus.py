"""The Zenoh implementation of the bus, and the session helpers every process uses.

Zenoh calls subscriber callbacks on its own threads; those callbacks only put the sample on
a queue (never call Zenoh, never block). The owning loop runs the handlers on its own thread
with ``drain`` / ``wait_until``, so components written for the in-memory bus (which calls
handlers synchronously) run unchanged. A handler that raises (a bug, or input nobody
foresaw) loses that one message, counted in ``handler_errors``; the loop goes on. A
queryable whose answer raises replies ``{"ok": false, "error": ...}``.

Endpoints: every process is a client of the router endpoints given by ``--connect`` or the
environment variable ``CPF_ZENOH_CONNECT`` (comma-separated, default ``tcp/127.0.0.1:7447``);
multicast scouting is off; ``--zenoh-config FILE`` loads a Zenoh JSON5 configuration instead
(then the endpoint options are applied on top of it; with neither, the file's own endpoints).
:func:`open_session` turns a refused session into one line naming the endpoints.
"""

from __future__ import annotations

import json
import os
import queue
import re
import sys
import threading
from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field

import zenoh

from cpf.clock import MONOTONIC
from cpf.bus import Handler, drain_until, key_matches
from cpf.wire import max_payload_bytes

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
MAX_PENDING = 200_000      # samples waiting for the owner's loop beyond which new ones are dropped
MAX_QUERY_BYTES = 64 * 1024   # a query payload beyond this is answered ok: false unread


_RUST_LOCATION = re.compile(r"\s+at\s+\S+\.rs:\d+\.?")


def zenoh_reason(exc: BaseException | str) -> str:
    """What a Zenoh error (or log line) says, on one line without the Rust source locations
    (``at /root/.cargo/.../tcp.rs:61.``) it carries."""
    text = " ".join(_RUST_LOCATION.sub("", str(exc)).split())
    return text.rstrip(". ") or "refused"


def default_endpoints() -> list[str]:
    env = os.environ.get("CPF_ZENOH_CONNECT", "")
    return [e.strip() for e in env.split(",") if e.strip()] or [DEFAULT_ENDPOINT]


def zenoh_config(mode: str = "client", connect: Iterable[str] | None = None,
                 listen: Iterable[str] | None = None, config_file: str | None = None) -> zenoh.Config:
    """A Zenoh configuration: mode, endpoints, multicast scouting off."""
    cfg = zenoh.Config.from_file(config_file) if config_file else zenoh.Config()
    cfg.insert_json5("mode", json.dumps(mode))
    if connect is not None:
        cfg.insert_json5("connect/endpoints", json.dumps(list(connect)))
    if listen is not None:
        cfg.insert_json5("listen/endpoints", json.dumps(list(listen)))
    if not config_file:
        cfg.insert_json5("scouting/multicast/enabled", "false")
    return cfg


def client_config(connect: Iterable[str] | None = None, config_file: str | None = None) -> zenoh.Config:
    """Client mode. Endpoints: ``connect``, else ``$CPF_ZENOH_CONNECT``, else the configuration
    file's own ``connect/endpoints`` when it has some (a ``cpf secure init`` file), else
    ``tcp/127.0.0.1:7447``."""
    if connect:
        endpoints: list[str] | None = list(connect)
    elif os.environ.get("CPF_ZENOH_CONNECT", "").strip() or not config_file:
        endpoints = default_endpoints()
    else:
        endpoints = None if file_endpoints(config_file) else default_endpoints()
    return zenoh_config("client", endpoints, config_file=config_file)


def file_endpoints(config_file: str | None) -> list[str]:
    """The ``connect/endpoints`` of a Zenoh configuration file ([] if none or no file)."""
    if not config_file:
        return []
    try:
        return list(json.loads(zenoh.Config.from_file(config_file).get_json("connect/endpoints")) or [])
    except (zenoh.ZError, ValueError, TypeError):
        return []


def file_listen_endpoints(config_file: str | None) -> list[str]:
    """The ``listen/endpoints`` of a Zenoh configuration file ([] if none or no file)."""
    if not config_file:
        return []
    try:
        return config_endpoints(zenoh.Config.from_file(str(config_file)), ("listen",))
    except zenoh.ZError:
        return []


class SessionError(RuntimeError):
    """No Zenoh session could be opened; the message names the endpoints (one line)."""


def config_endpoints(cfg: zenoh.Config, sections: Iterable[str] = ("connect",)) -> list[str]:
    """The endpoints of a configuration: of the first of ``sections`` that has some."""
    for section in sections:
        try:
            found = json.loads(cfg.get_json(f"{section}/endpoints"))
        except (zenoh.ZError, ValueError, TypeError):
            continue
        if isinstance(found, dict):          # {"router": [...], "peer": [...]} form
            found = [e for v in found.values() for e in (v or [])]
        if found:
            return [str(e) for e in found]
    return []


def open_session(cfg: zenoh.Config) -> zenoh.Session:
    """``zenoh.open(cfg)``, or SessionError naming the endpoints: nothing listens there, or the
    router refused the link (under mutual TLS: no certificate, or one of another CA)."""
    try:
        return zenoh.open(cfg)
    except zenoh.ZError as exc:
        from cpf.refusal import link_refusal

        where = ", ".join(config_endpoints(cfg)) or "(no endpoint configured)"
        why = link_refusal(cfg, config_endpoints(cfg))
        if why is not None:              # a router is there and refused this client
            raise SessionError(f"cannot open a Zenoh session to {where}: {why}") from None
        reason = str(exc).split(" at /", 1)[0].strip().splitlines()[0] if str(exc) else "refused"
        raise SessionError(f"cannot open a Zenoh session to {where}: no router answers there, "
                           f"or it refused this client (TLS: no certificate, or one from another "
                           f"CA) [{reason}]") from None


def connect_retry_s(default: float = 10.0) -> float:
    """How long a process waits for its router at start [s]: ``$CPF_CONNECT_RETRY_S`` if set
    (seconds, > 0 and < 1e6; ConfigError naming the variable for anything else), else
    ``default``."""
    from cpf.errors import ConfigError

    text = os.environ.get("CPF_CONNECT_RETRY_S", "").strip()
    if not text:
        return default
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not 0.0 < value < 1e6:             # also refuses NaN
        shown = text if len(text) <= 40 else text[:37] + "..."
        raise ConfigError(f"CPF_CONNECT_RETRY_S={shown!r}: expected seconds, a number > 0 and "
                          "< 1e6 (unset: 10)")
    return value


def open_client(connect: Iterable[str] | None = None, config_file: str | None = None,
                retry_s: float | None = None, stop: threading.Event | None = None) -> zenoh.Session:
    """A client session to the router (``connect``, else $CPF_ZENOH_CONNECT, else the
    configuration file's own endpoints, else the default), retried for ``retry_s`` (the router
    may be starting; None: ``connect_retry_s()``); ConfigError for endpoints or a configuration
    file Zenoh refuses, or a bad $CPF_CONNECT_RETRY_S,
    RouterUnreachable (naming the endpoints, and that under mutual TLS a missing or foreign
    certificate is refused the same way) when none let it in in time, KeyboardInterrupt when
    ``stop`` is set first."""
    from cpf.errors import ConfigError, RouterUnreachable

    retry_s = connect_retry_s() if retry_s is None else retry_s
    try:
        cfg = client_config(connect, config_file)
    except zenoh.ZError as exc:
        where = f"--zenoh-config {config_file}" if config_file else \
            f"endpoints {', '.join(connect or default_endpoints())}"
        raise ConfigError(f"{where}: refused by Zenoh ({' '.join(str(exc).split())[:200]})") from None
    deadline = MONOTONIC.now() + retry_s
    waiter = stop or threading.Event()
    while True:
        try:
            return open_session(cfg)
        except SessionError as exc:
            if waiter.is_set():
                raise KeyboardInterrupt from None        # stopped while waiting: not an error
            if MONOTONIC.now() >= deadline:
                raise RouterUnreachable(f"{exc} (tried for {retry_s:g} s; start a router with "
                                        f"`cpf router` or give --connect)") from None
            waiter.wait(0.2)


@dataclass
class ZenohBus:
    """``cpf.bus.Bus`` over an open Zenoh session (the caller owns and closes the session)."""

    session: zenoh.Session
    _inbox: queue.SimpleQueue = field(default_factory=queue.SimpleQueue)
    _publishers: dict = field(default_factory=dict)
    _handles: list = field(default_factory=list)
    _handlers: list = field(default_factory=list)
    _alive: dict[str, set] = field(default_factory=dict)
    _lock: threading.Lock = field(default_factory=threading.Lock)
    handler_errors: Counter = field(default_factory=Counter)   # "key: ExcType" -> count
    dropped: Counter = field(default_factory=Counter)          # oversize / backlog samples

    # -- Bus interface -------------------------------------------------------------------
    def publish(self, key: str, payload: bytes) -> None:
        """Publish reliably: a full transmission queue blocks rather than drops (Zenoh's default
        for puts is to drop), so the recorder gets every message the agents say they sent."""
        pub = self._publishers.get(key)
        if pub is None:
            pub = self.session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
            self._publishers[key] = pub
        pub.put(payload)

    def publish_many(self, keys: Sequence[str], payloads: Sequence[bytes]) -> None:
        """``publish`` of each (key, payload) in turn."""
        for key, payload in zip(keys, payloads):
            self.publish(key, payload)

    def subscribe(self, pattern: str, handler: Handler) -> None:
        """Handler runs on the owner's thread, from ``drain``/``wait_until``. A payload larger
        than its key kind allows (``cpf.wire.max_payload_bytes``), or one arriving while
        MAX_PENDING samples already wait, is dropped before it is queued (``dropped``)."""
        slot = len(self._handlers)
        self._handlers.append(handler)
        inbox = self._inbox
        dropped = self.dropped

        def callback(sample: zenoh.Sample) -> None:
            key = str(sample.key_expr)
            payload = sample.payload
            if len(payload) > max_payload_bytes(key):
                dropped["oversize"] += 1
            elif inbox.qsize() >= MAX_PENDING:
                dropped["backlog"] += 1
            else:
                inbox.put((slot, key, payload.to_bytes()))

        self._handles.append(self.session.declare_subscriber(pattern, callback))

    def drain(self, timeout_s: float | None = None) -> int:
        """Run the handlers of every queued sample; wait up to timeout_s for the first one."""
        count = 0
        try:
            item = self._inbox.get(timeout=timeout_s) if timeout_s else self._inbox.get_nowait()
            while True:
                slot, key, payload = item
                try:
                    self._handlers[slot](key, payload)
                except Exception as exc:  # noqa: BLE001 - one bad message never ends a loop
                    self._handler_failed(key, exc)
                count += 1
                item = self._inbox.get_nowait()
        except queue.Empty:
            return count

    def wait_until(self, predicate: Callable[[], bool], timeout_s: float,
                   stop: threading.Event | None = None) -> bool:
        """Drain until predicate() holds; False on timeout or when ``stop`` is set."""
        return drain_until(self.drain, predicate, timeout_s, stop)

    def _handler_failed(self, key: str, exc: Exception) -> None:
        """A handler raised: count it by key and exception type, report the first of each."""
        what = f"{key}: {type(exc).__name__}"
        self.handler_errors[what] += 1
        if self.handler_errors[what] == 1:
            print(f"cpf: dropped a message on {key} whose handler raised "
                  f"{type(exc).__name__}: {exc} (further ones counted)", file=sys.stderr, flush=True)

    # -- liveliness and queries ----------------------------------------------------------
    def declare_token(self, key: str) -> zenoh.LivelinessToken:
        token = self.session.liveliness().declare_token(key)
        self._handles.append(token)
        return token

    def watch_alive(self, pattern: str, on_change: Callable[[], None] | None = None) -> None:
        """Track the live tokens under pattern (``alive(pattern)``), history included;
        ``on_change()`` (Zenoh's thread: it must not block) after each change."""
        alive = self._alive.setdefault(pattern, set())
        lock = self._lock

        def callback(sample: zenoh.Sample) -> None:
            with lock:
                if sample.kind == zenoh.SampleKind.PUT:
                    alive.add(str(sample.key_expr))
                else:
                    alive.discard(str(sample.key_expr))
            if on_change is not None:
                on_change()

        self._handles.append(
            self.session.liveliness().declare_subscriber(pattern, callback, history=True))

    def alive(self, pattern: str) -> set[str]:
        with self._lock:
            return set(self._alive.get(pattern, ()))

    def queryable(self, key: str, answer: Callable[[str, bytes], bytes]) -> None:
        """Serve queries on key; ``answer(key, payload) -> reply`` runs on the owner's thread."""
        slot = len(self._handlers)
        replies: dict[int, zenoh.Query] = {}

        def handler(_key: str, token: bytes) -> None:
            q = replies.pop(int(token))
            try:
                try:
                    size = len(q.payload) if q.payload else 0
                    if size > MAX_QUERY_BYTES:
                        raise ValueError(f"query payload of {size} bytes (at most {MAX_QUERY_BYTES})")
                    reply = answer(str(q.key_expr), q.payload.to_bytes() if q.payload else b"")
                except Exception as exc:  # noqa: BLE001 - a query never takes the process down
                    self._handler_failed(key, exc)
                    reply = json.dumps({"ok": False, "error": f"{type(exc).__name__}: {exc}"[:300]}).encode()
                q.reply(q.key_expr, reply)
            finally:
                q.drop()

        self._handlers.append(handler)
        counter = iter(range(1 << 62))
        inbox = self._inbox

        def callback(q: zenoh.Query) -> None:
            n = next(counter)
            replies[n] = q
            inbox.put((slot, key, str(n).encode()))

        self._handles.append(self.session.declare_queryable(key, callback, complete=True))

    def close(self) -> None:
        for h in reversed(self._handles):
            try:
                h.undeclare()
            except Exception:  # noqa: BLE001 - closing anyway
                pass
        for p in self._publishers.values():
            try:
                p.undeclare()
            except Exception:  # noqa: BLE001
                pass
        self._handles.clear()
        self._publishers.clear()


def query(session: zenoh.Session, key: str, payload: bytes = b"", timeout_s: float = 3.0) -> list[bytes]:
    """Replies to a query (ok replies only)."""
    return [r.ok.payload.to_bytes() for r in session.get(key, payload=payload, timeout=timeout_s)
            if r.ok is not None]


def matches_any(patterns: Iterable[str], key: str) -> bool:
    return any(key_matches(p, key) for p in patterns)
