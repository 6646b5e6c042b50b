"""Link models: is a packet sent on the directed edge src -> dst at time t delivered?

Each model is declared once, as one class: its fields are the scenario's ``link:`` keys
(validated on construction: unknown keys, NaN and out-of-range values refused) and its methods
are the runtime model netem runs (pure functions over numpy arrays of edges; ``cpf.links.model``
says what they are). ``LINK_MODELS`` is the one registry: the scenario schema, netem's relay and
live link control all take their models from it. Two families, and a replay:

- time-scheduled (``scheduled.py``: always, periodic, scripted): the edge state is a function
  of time; nothing is drawn;
- packet-random (``packet_random.py``: bernoulli, gilbert_elliott): each packet draws exactly
  one uniform from its directed edge's own generator;
- trace (``trace.py``): a recorded trace's fates and delays, replayed.

A new model: a class in one of these modules (or a new one), its entry in ``LINK_MODELS``, and
its test (tests/unit/test_links.py).
"""

from __future__ import annotations

from typing import Annotated, Union

from pydantic import Field

from cpf.links.model import TIME_EPS_S, LinkModel
from cpf.links.packet_random import Bernoulli, GilbertElliott
from cpf.links.scheduled import AlwaysUp, Periodic, Scripted, Window
from cpf.links.trace import Trace

#: The registry: every link model a scenario may name, by its ``model`` key.
LINK_MODELS: dict[str, type[LinkModel]] = {
    m.name(): m for m in (AlwaysUp, Periodic, Bernoulli, GilbertElliott, Scripted, Trace)}

#: A link model in a scenario: the one the mapping's ``model`` key names.
LinkModelSpec = Annotated[Union[tuple(LINK_MODELS.values())], Field(discriminator="model")]

__all__ = ["LINK_MODELS", "LinkModel", "LinkModelSpec", "TIME_EPS_S", "AlwaysUp", "Periodic",
           "Scripted", "Window", "Bernoulli", "GilbertElliott", "Trace"]
