"""Build the link plan of a mission from its scenario's ``link`` section (the models are the
scenario's own objects: ``cpf.links`` declares each once, schema and runtime)."""

from __future__ import annotations

import dataclasses

import numpy as np

from cpf.acoustics import ChannelParams
from cpf.scenario import ChannelSpec, LinkSpec, MacSpec, Scenario
from netem.links import LinkPlan
from netem.mac import MacParams


def link_plan(link: LinkSpec, seed: int) -> LinkPlan:
    """The link models of a ``link`` section (default and per-edge overrides) under ``seed``,
    without physical channel or medium: what live link control's ``set`` swaps in (the relay
    keeps the scenario's channel and medium)."""
    return LinkPlan(link.default, {tuple(sorted(o.edge)): o.spec for o in link.overrides}, seed)


def physical_from_config(cfg: ChannelSpec | None) -> ChannelParams | None:
    """The physical channel of a scenario's ``link.channel`` (None if absent)."""
    return None if cfg is None else ChannelParams(**cfg.model_dump())


def mac_from_config(cfg: MacSpec) -> MacParams:
    return MacParams(**cfg.model_dump())


def plan_from_scenario(scenario: Scenario) -> LinkPlan:
    return dataclasses.replace(link_plan(scenario.link, scenario.seed),
                               physical=physical_from_config(scenario.link.channel),
                               mac=mac_from_config(scenario.link.mac))


def planned_disconnection(scenario: Scenario, edges, ticks: int) -> float | None:
    """The link plan's own alpha: the fraction of ticks 0..ticks-1 at which the communication
    graph is not connected when every vehicle sends once a tick (fresh channels of the plan,
    netem's seeds: the draws a periodic mission's netem makes). None where the plan alone does
    not decide it: event-triggered transmission, a physical channel, propagation delay or a
    medium-access scheme (they depend on positions or on what was sent)."""
    from cpf.graph import connected_rows

    sc = scenario
    if (sc.coordination.transmit.mode != "periodic" or sc.link.channel is not None
            or sc.link.delay.propagation or sc.link.mac.type != "none" or not edges or ticks < 1):
        return None
    plan = link_plan(sc.link, sc.seed)
    ids = sorted({v for e in edges for v in e})
    index = {v: n for n, v in enumerate(ids)}
    src = [i for i, _ in edges] + [j for _, j in edges]
    dst = [j for _, j in edges] + [i for i, _ in edges]
    channels = plan.channels(src, dst)
    rows = np.arange(len(src))
    dt = 1.0 / sc.rates.control_hz
    E = len(edges)
    edge_up = np.empty((ticks, E), dtype=bool)
    for k in range(ticks):
        ok = channels.delivered(k * dt, rows)
        edge_up[k] = ok[:E] & ok[E:]
    pairs = [(index[i], index[j]) for i, j in edges]
    return float(1.0 - connected_rows(len(ids), pairs, edge_up).mean())
