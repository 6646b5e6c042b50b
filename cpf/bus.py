"""The bus between components: a small interface, an in-memory implementation.

Components publish bytes on key expressions (``cpf.keys``) and subscribe with patterns in
Zenoh's syntax (``*`` one chunk, ``**`` any number of chunks). Handlers must not block: they
store what they get. A process loop runs the handlers of what has arrived on its own thread
with ``drain`` / ``wait_until`` (waiting on the data, a timeout only as a liveness guard),
says it is there with a liveliness token and watches the others' (``declare_token``,
``watch_alive``, ``alive``), and may answer queries (``queryable``). The Zenoh implementation
of the same interface (``cpf.zbus.ZenohBus``) lives with the distributed runtime.

``InMemoryBus`` runs a handler on the thread that subscribed it: at once when that thread
publishes (the in-process reference simulation, one thread: synchronous, in publication
order, deterministic), otherwise queued until that thread drains, as on Zenoh (a process loop
in a test thread, fed by the test).
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol
from cpf.clock import MONOTONIC

Handler = Callable[[str, bytes], None]
Answer = Callable[[str, bytes], bytes]

WAIT_SLICE_S = 0.05      # how often a wait looks at the stop event and the liveliness tokens
DEPARTURE_GRACE_S = 1.0
"""How long [s, wall] a process still waits for the last samples of a peer whose liveliness
token has gone: Zenoh does not order a token's withdrawal with its owner's samples (the
declaration travels at its own priority and reaches this process on another thread), so an
agent's last command can arrive after the plant has seen the agent leave."""


class Bus(Protocol):
    def publish(self, key: str, payload: bytes) -> None: ...
    def publish_many(self, keys: Sequence[str], payloads: Sequence[bytes]) -> None: ...
    def subscribe(self, pattern: str, handler: Handler) -> None: ...
    def drain(self, timeout_s: float | None = None) -> int: ...
    def wait_until(self, predicate: Callable[[], bool], timeout_s: float,
                   stop: threading.Event | None = None) -> bool: ...
    def declare_token(self, key: str) -> object: ...
    def watch_alive(self, pattern: str) -> None: ...
    def alive(self, pattern: str) -> set[str]: ...
    def queryable(self, key: str, answer: Answer) -> None: ...


def key_matches(pattern: str, key: str) -> bool:
    """Zenoh-style match of a key against a pattern with ``*`` and ``**`` chunks."""

    def match(p: list[str], k: list[str]) -> bool:
        if not p:
            return not k
        if p[0] == "**":
            return any(match(p[1:], k[i:]) for i in range(len(k) + 1))
        if not k:
            return False
        return (p[0] == "*" or p[0] == k[0]) and match(p[1:], k[1:])

    return match(pattern.split("/"), key.split("/"))


def drain_until(drain: Callable[[float], int], predicate: Callable[[], bool], timeout_s: float,
                stop: threading.Event | None = None) -> bool:
    """A bus's ``wait_until``: ``drain`` (waiting up to its argument [s] for data) until
    predicate() holds; False after timeout_s or once ``stop`` is set."""
    deadline = MONOTONIC.now() + timeout_s
    while not predicate():
        if stop is not None and stop.is_set():
            return False
        left = deadline - MONOTONIC.now()
        if left <= 0:
            return False
        drain(min(left, WAIT_SLICE_S))
    return True


class Token:
    """A liveliness token of the in-memory bus; ``undeclare`` withdraws it (a process leaving)."""

    def __init__(self, bus: InMemoryBus, key: str) -> None:
        self._bus, self.key, self.owner = bus, key, threading.get_ident()

    def undeclare(self) -> None:
        self._bus._withdraw(self)


@dataclass
class InMemoryBus:
    """In-process bus (module docstring); counts what it delivered."""

    _subs: list[tuple[str, Handler, int]] = field(default_factory=list)
    _cache: dict[str, tuple[tuple[Handler, int], ...]] = field(default_factory=dict)
    _inboxes: dict[int, deque] = field(default_factory=dict)     # thread id -> queued deliveries
    _tokens: list[Token] = field(default_factory=list)
    _answers: dict[str, tuple[Answer, int]] = field(default_factory=dict)
    _changed: threading.Condition = field(default_factory=threading.Condition)
    delivered: int = 0

    def subscribe(self, pattern: str, handler: Handler) -> None:
        with self._changed:
            self._subs.append((pattern, handler, threading.get_ident()))
            self._cache.clear()

    def publish(self, key: str, payload: bytes) -> None:
        handlers = self._cache.get(key)
        if handlers is None:
            with self._changed:
                handlers = tuple((h, owner) for p, h, owner in self._subs if key_matches(p, key))
                self._cache[key] = handlers
        me = threading.get_ident()
        for handler, owner in handlers:
            if owner == me:
                handler(key, payload)
                self.delivered += 1
            else:
                self._post(owner, handler, key, payload)

    def publish_many(self, keys: Sequence[str], payloads: Sequence[bytes]) -> None:
        """``publish`` of each (key, payload) in turn (netem's relay: a tick's arrivals)."""
        cache, me, delivered = self._cache, threading.get_ident(), 0
        for key, payload in zip(keys, payloads):
            handlers = cache.get(key)
            if handlers is None:
                self.publish(key, payload)
                continue
            for handler, owner in handlers:
                if owner == me:
                    handler(key, payload)
                    delivered += 1
                else:
                    self._post(owner, handler, key, payload)
        self.delivered += delivered

    def _post(self, owner: int, handler: Handler, key: str, payload: bytes) -> None:
        with self._changed:
            self._inboxes.setdefault(owner, deque()).append((handler, key, payload))
            self._changed.notify_all()

    def drain(self, timeout_s: float | None = None) -> int:
        """Run the handlers of what other threads published to this thread's subscriptions;
        wait up to timeout_s for the first one."""
        me = threading.get_ident()
        with self._changed:
            inbox = self._inboxes.get(me)
            if timeout_s and not inbox:
                self._changed.wait_for(lambda: self._inboxes.get(me), timeout_s)
                inbox = self._inboxes.get(me)
            items = list(inbox) if inbox else []
            if inbox:
                inbox.clear()
        for handler, key, payload in items:
            handler(key, payload)
        self.delivered += len(items)
        return len(items)

    def wait_until(self, predicate: Callable[[], bool], timeout_s: float,
                   stop: threading.Event | None = None) -> bool:
        """Drain until predicate() holds; False on timeout or when ``stop`` is set."""
        return drain_until(self.drain, predicate, timeout_s, stop)

    # -- liveliness and queries ----------------------------------------------------------
    def declare_token(self, key: str) -> Token:
        token = Token(self, key)
        with self._changed:
            self._tokens.append(token)
            self._changed.notify_all()
        return token

    def _withdraw(self, token: Token) -> None:
        with self._changed:
            if token in self._tokens:
                self._tokens.remove(token)
            self._changed.notify_all()

    def watch_alive(self, pattern: str) -> None:
        """Nothing to set up: every token of the bus is known."""

    def alive(self, pattern: str) -> set[str]:
        with self._changed:
            return {t.key for t in self._tokens if key_matches(pattern, t.key)}

    def queryable(self, key: str, answer: Answer) -> None:
        """Serve queries on key; ``answer`` runs on the thread that declared it (``query``)."""
        with self._changed:
            self._answers[key] = (answer, threading.get_ident())

    def query(self, key: str, payload: bytes = b"", timeout_s: float = 3.0) -> list[bytes]:
        """The replies to a query (one per queryable whose key matches; none after timeout_s
        when its owner does not drain)."""
        with self._changed:
            targets = [(k, a, o) for k, (a, o) in self._answers.items() if key_matches(k, key)]
        replies: list[bytes] = []
        for qkey, answer, owner in targets:
            if owner == threading.get_ident():
                replies.append(answer(qkey, payload))
                continue
            done = threading.Event()
            got: list[bytes] = []
            self._post(owner, lambda k, p, a=answer, g=got, d=done: (g.append(a(k, p)), d.set()),
                       qkey, payload)
            if done.wait(timeout_s):
                replies += got
        return replies

    def close(self) -> None:
        """Withdraw the tokens declared on this thread (its process leaves the bus)."""
        me = threading.get_ident()
        with self._changed:
            self._tokens = [t for t in self._tokens if t.owner != me]
            self._changed.notify_all()
