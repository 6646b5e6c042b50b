"""Build the link plan of a mission from its scenario's ``link`` section."""

from __future__ import annotations

from cpf.scenario import Scenario
from cpf.linktrace import read_trace
from netem import links
from cpf.acoustics import ChannelParams
from netem.mac import MacParams

_MODELS = {
    "always": links.AlwaysUp,
    "periodic": links.Periodic,
    "bernoulli": links.Bernoulli,
    "gilbert_elliott": links.GilbertElliott,
}


def spec_from_config(cfg) -> object:
    """A netem link-model spec from a scenario link-model entry."""
    data = cfg.model_dump()
    model = data.pop("model")
    if model == "trace":
        return links.Trace(read_trace(data["file"], key="link.file"), source=data["file"])
    if model == "scripted":
        return links.Scripted(tuple(
            links.Window(w["start_s"], w["end_s"], tuple(tuple(e) for e in w["edges"]))
            for w in data["windows"]))
    return _MODELS[model](**data)


def physical_from_config(cfg) -> ChannelParams | None:
    """The physical channel of a scenario's ``link.channel`` (None if absent)."""
    return None if cfg is None else ChannelParams(**cfg.model_dump())


def mac_from_config(cfg) -> MacParams:
    return MacParams(**cfg.model_dump())


def plan_from_scenario(scenario: Scenario) -> links.LinkPlan:
    overrides = {tuple(sorted(o.edge)): spec_from_config(o.spec) for o in scenario.link.overrides}
    return links.LinkPlan(spec_from_config(scenario.link.default), overrides, scenario.seed,
                          physical=physical_from_config(scenario.link.channel),
                          mac=mac_from_config(scenario.link.mac))
