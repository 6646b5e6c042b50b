"""``cpf gs status``: what a running fleet is doing, read off the bus by a client session.

Modules: ``session`` (sessions, discovery, netem's answer), ``model`` (what is known of the
fleet, no I/O; the snapshot types), ``watch`` (the subscriptions feeding the model), ``render``
(the rich table), ``cli`` (the command).

A snapshot listens for ``listen_s`` wall seconds to the fleet's liveliness tokens
(``cpf/<fleet>/alive/**``, history included) and telemetry (``cpf/<fleet>/v/*/telemetry``), then
asks netem (``cpf/<fleet>/ctl/links``, ``{"op": "show"}``) for the link model and cut edges.

Per vehicle: the last telemetry (tick k, mission time t_s [s], gamma [-], gamma_dot [1/s],
|e| [m], neighbours heard N_i,p and the age [s, mission time] of each neighbour's last packet,
realtime loop overruns), whether its agent and plant tokens are present, and ``lost``: the agent
token is gone although the agent was seen (its token or its telemetry during the watch, or its
packets in a neighbour's table). Fleet: netem and recorder alive, link model, cut edges and the
coordination error max_ij |gamma_i - gamma_j| of the running vehicles, taken at the latest tick
k all of them have reported (extrapolated with gamma_dot to a common time if there is none).

No fleet (no token within ``listen_s``) or no router at the endpoint: ``FleetNotRunning``;
``status`` prints it as one line on stderr and returns 2.
"""

from ground_station.status.cli import fleet_status, status
from ground_station.status.model import (FleetModel, FleetStatus, VehicleStatus,
                                         coordination_point)
from ground_station.status.session import (FleetNotRunning, alive_tokens, ask_links,
                                           discover_fleet, endpoints, no_fleet_message,
                                           open_session)
from ground_station.status.watch import FleetWatch

__all__ = ["FleetModel", "FleetNotRunning", "FleetStatus", "FleetWatch", "VehicleStatus",
           "alive_tokens", "ask_links", "coordination_point", "discover_fleet", "endpoints",
           "fleet_status", "no_fleet_message", "open_session", "status"]
