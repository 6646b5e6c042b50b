"""netem's link control: the ``ctl/links`` query interface over a relay (cut and restore
edges, partition, heal, change the link model live; JSON in, JSON out)."""

from __future__ import annotations

import json

from pydantic import ValidationError

from cpf.scenario import LinkSpec
from cpf.vehicle import format_validation_error
from cpf.wire import decode_json
from netem.plan import link_plan
from netem.relay import AcousticRelay


MAX_QUERY_BYTES = 64 * 1024     # a link-control request is a few hundred bytes
OPS = ("show", "down", "up", "partition", "heal", "set")


class LinkControl:
    """The ``ctl/links`` query interface over a relay (JSON in, JSON out).

    Every payload gets an answer: ``{"ok": true, ...}`` for a valid request, otherwise
    ``{"ok": false, "error": <what is wrong>}`` (not JSON, not an object, unknown op, an edge
    that is not two vehicle ids of the graph, ...); nothing a client sends raises out of
    ``answer``. ``refused`` counts the refusals by reason."""

    def __init__(self, relay: AcousticRelay, seed: int, events: list) -> None:
        self.relay, self.seed, self.events = relay, seed, events
        self.edges = {tuple(sorted(e)) for e in relay.edges}
        self.vehicles = {v for e in self.edges for v in e}
        self.refused: dict[str, int] = {}

    def answer(self, _key: str, payload: bytes) -> bytes:
        try:
            req = self._parse(payload)
            reply = self._apply(req) if isinstance(req, dict) else {"ok": False, "error": req}
        except (ValueError, KeyError, TypeError, OverflowError) as exc:
            reply = {"ok": False, "error": str(exc) or type(exc).__name__}
        except Exception as exc:  # noqa: BLE001 - a query never takes netem down
            reply = {"ok": False, "error": f"internal error: {type(exc).__name__}: {exc}"}
        if not reply.get("ok"):
            reason = str(reply["error"]).split(":")[0][:60]
            self.refused[reason] = self.refused.get(reason, 0) + 1
        return json.dumps(reply).encode()

    @staticmethod
    def _parse(payload: bytes) -> dict | str:
        """The request object, or why there is none."""
        if not payload:
            return {"op": "show"}
        if len(payload) > MAX_QUERY_BYTES:
            return f"request too long ({len(payload)} bytes > {MAX_QUERY_BYTES})"
        req = decode_json(payload)      # None for non-UTF-8, non-JSON, NaN, deep nesting, non-object
        if req is None:
            return "request is not a JSON object (expected e.g. {\"op\": \"show\"})"
        return req

    def _vehicle(self, value) -> int:
        if isinstance(value, bool) or not isinstance(value, int) or value not in self.vehicles:
            raise ValueError(f"bad vehicle {value!r}: expected one of {sorted(self.vehicles)}")
        return value

    def _edge(self, value) -> tuple[int, int]:
        if not isinstance(value, list) or len(value) != 2:
            raise ValueError(f"bad edge {value!r}: expected [i, j], two vehicle ids")
        i, j = self._vehicle(value[0]), self._vehicle(value[1])
        edge = (min(i, j), max(i, j))
        if edge not in self.edges:
            raise ValueError(f"edge {i}-{j} is not in the communication graph")
        return edge

    def _apply(self, req: dict) -> dict:
        op = req.get("op", "show")
        if not isinstance(op, str) or op not in OPS:
            raise ValueError(f"unknown op {op!r} ({', '.join(OPS)})")
        if op in ("down", "up") and "edge" not in req:
            raise ValueError(f"op {op}: needs an edge [i, j]")
        if op == "down":
            self.relay.cut_edge(*self._edge(req["edge"]))
        elif op == "up":
            self.relay.restore_edge(*self._edge(req["edge"]))
        elif op == "partition":
            groups = req.get("groups")
            if not isinstance(groups, list) or len(groups) < 2 or not all(
                    isinstance(g, list) and g for g in groups):
                raise ValueError(f"bad groups {groups!r}: expected [[i, ...], [j, ...], ...]")
            groups = [set(self._vehicle(v) for v in g) for g in groups]
            for i, j in self.edges:
                if not any(i in g and j in g for g in groups):
                    self.relay.cut_edge(i, j)
        elif op == "heal":
            self.relay.cut.clear()
        elif op == "set":
            if not isinstance(req.get("model"), dict):
                raise ValueError("op set: needs a model object, e.g. {\"model\": \"always\"}")
            try:
                spec = LinkSpec.model_validate(req["model"])
            except ValidationError as exc:
                raise ValueError(f"bad model: {format_validation_error(exc)}") from None
            self.relay.set_plan(link_plan(spec, self.seed))
        if op != "show":
            self.events.append({"event": "control", "detail": json.dumps(req)})
        cut = sorted({tuple(sorted(e)) for e in self.relay.cut})
        return {"ok": True, "op": op, "cut": [list(e) for e in cut],
                "model": self.relay.plan.describe(), "stats": dict(self.relay.stats)}
