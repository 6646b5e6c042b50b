"""Build the link plan of a mission from its scenario's ``link`` section (the models are the
scenario's own objects: ``cpf.links`` declares each once, schema and runtime)."""

from __future__ import annotations

import dataclasses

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
