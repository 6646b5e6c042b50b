"""How well a distributed run went, from its recording: what ``metrics.json`` alone does not
say. ``cpf launch`` writes it as the ``run`` key of metrics.json, states it in its last line,
and exits non-zero (``DEGRADED_EXIT_CODE``) when the run degraded past a threshold.

``run`` keys: ``clock``; ``ticks_planned`` and ``ticks_covered`` (the ticks of the series: every
vehicle's telemetry present); ``complete``; per vehicle ``ticks_reported``, ``overruns``
(realtime ticks started more than half a period late), ``overrun_fraction``, ``late_ms_max``
(wall-clock lateness of a tick's start), ``rejected`` (malformed or unexpected inputs the agent
dropped, by reason); ``failed`` and ``lost`` processes (from the launcher); ``events``: what the
agents reported (``failed``: e.g. a lockstep stall, with who waited for what; ``conflict``: e.g.
two clock messages for one tick, two mission epochs), each ``{vehicle, event, t_s, what}``;
``degraded``: the reasons, empty when the run is sound.

Thresholds: a run is degraded when its series covers less than ``MIN_COVERAGE`` of the planned
ticks, when some vehicle overran more than ``MAX_OVERRUN_FRACTION`` of its ticks, when a
process failed or was lost, or when an agent reported a failure or a conflict of its inputs.
"""

from __future__ import annotations

from cpf import keys
from cpf.scenario import Scenario
from cpf.wire import Telemetry, VehicleEvent
from ground_station.recording import Recording

MIN_COVERAGE = 0.99
MAX_OVERRUN_FRACTION = 0.25
DEGRADED_EXIT_CODE = 4           # 3 is a divergence (deploy.launch.EXIT_DIVERGED)


def run_health(rec: Recording, scenario: Scenario, fleet: str, ticks_covered: int, *,
               clock: str, failed: list[str] = (), lost: list[str] = ()) -> dict:
    """The ``run`` section (see the module docstring)."""
    planned = int(round(scenario.duration_s * scenario.rates.control_hz))
    vehicles, degraded = {}, []
    for vid in scenario.ids:
        msgs = rec.typed(keys.telemetry(fleet, vid), Telemetry)
        overruns = max((m.overruns for m in msgs if m.overruns is not None), default=0)
        late = [m.late_ms for m in msgs if m.late_ms is not None]
        rejected = (msgs[-1].rejected or {}) if msgs else {}
        ticks = len({m.k for m in msgs})
        fraction = overruns / ticks if ticks else 0.0
        vehicles[str(vid)] = {"ticks_reported": ticks, "overruns": overruns,
                              "overrun_fraction": fraction,
                              "late_ms_max": max(late) if late else None,
                              "rejected": {str(k): v for k, v in rejected.items()}}
        if fraction > MAX_OVERRUN_FRACTION:
            degraded.append(f"vehicle {vid} overran {overruns} of {ticks} ticks "
                            f"({100 * fraction:.0f} % > {100 * MAX_OVERRUN_FRACTION:.0f} %)")
    if ticks_covered < MIN_COVERAGE * planned:
        degraded.append(f"the series covers {ticks_covered} of {planned} planned ticks")
    for name in failed:
        degraded.append(f"{name} failed")
    for name in lost:
        degraded.append(f"{name} lost")
    events = agent_events(rec, scenario, fleet)
    degraded += sorted({f"vehicle {e['vehicle']}: {e['event']}: {e['what']}" for e in events})
    return {"clock": clock, "ticks_planned": planned, "ticks_covered": int(ticks_covered),
            "complete": ticks_covered >= planned, "vehicles": vehicles,
            "failed": list(failed), "lost": list(lost), "events": events, "degraded": degraded}


def agent_events(rec: Recording, scenario: Scenario, fleet: str) -> list[dict]:
    """The agents' ``failed`` and ``conflict`` events in the recording, the first of each kind
    per vehicle (an event is published once; a replay of it is not a second one)."""
    found = {}
    for vid in scenario.ids:
        for m in rec.typed(keys.events(fleet, vid), VehicleEvent):
            if m.event in ("failed", "conflict") and m.vehicle == vid:
                found.setdefault((vid, m.event), {"vehicle": vid, "event": m.event,
                                                  "t_s": float(m.t_s), "what": str(m.what)[:300]})
    return list(found.values())


def summary_line(run: dict) -> str:
    """The launcher's last line: sound or DEGRADED, with the numbers."""
    worst = max(run["vehicles"].values(), key=lambda v: v["overrun_fraction"], default=None)
    late = [v["late_ms_max"] for v in run["vehicles"].values() if v["late_ms_max"] is not None]
    numbers = (f"{run['ticks_covered']}/{run['ticks_planned']} ticks"
               + (f", overruns up to {100 * worst['overrun_fraction']:.0f} % of ticks" if worst else "")
               + (f", lateness up to {max(late):.0f} ms" if late else ""))
    if run["degraded"]:
        return f"cpf launch: run DEGRADED ({numbers}): " + "; ".join(run["degraded"])
    return f"cpf launch: run ok ({numbers})"
