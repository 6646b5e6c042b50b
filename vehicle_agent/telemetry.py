"""A vehicle's telemetry message (``cpf.wire.Telemetry``) of one tick, from the fleet step's
typed rows, its coordinator and what the loop measured (``vehicle_agent.node.TickExtras``)."""

from __future__ import annotations

import math

import numpy as np

from cpf.timeseries.rows import TickRows
from cpf.wire import Telemetry
from vehicle_agent.coordinator import VehicleCoordinator


def _rpy(R) -> list[float]:
    """ZYX roll, pitch, yaw [rad] of one rotation matrix (as cpf.model.rot_to_rpy, for N = 1)."""
    (r00, _, _), (r10, _, _), (r20, r21, r22) = R.tolist()
    return [math.atan2(r21, r22), -math.asin(min(1.0, max(-1.0, r20))), math.atan2(r10, r00)]


def telemetry_message(rows: TickRows, i: int, coord: VehicleCoordinator, extras,
                      published: int) -> Telemetry:
    """The telemetry of row i (vehicle ``coord.vid``) of a tick; ``published``: the messages
    this agent has published so far, this one included."""
    detail = rows.detail
    e = rows.e_body_m[i]
    return Telemetry(
        vehicle=coord.vid, k=rows.k, t_s=rows.t_s, gamma=float(rows.gamma[i]),
        gamma_dot=float(rows.gamma_dot[i]), z=float(rows.z[i]), p_ned_m=rows.p_ned_m[i].tolist(),
        rpy_rad=_rpy(rows.R_body_ned[i]) if rows.R_body_ned is not None else rows.rpy_rad[i].tolist(),
        v_body_m_s=rows.v_body_m_s[i].tolist(), omega_body_rad_s=rows.omega_body_rad_s[i].tolist(),
        e_body_m=e.tolist(), e_norm_m=float(np.linalg.norm(e)),
        phi=rows.phi[i].tolist(), z2=rows.z2[i].tolist(), V=float(rows.V[i]),
        u_cmd=rows.u_cmd[i].tolist(), heard=list(rows.heard[i]),
        ages_s={str(j): a for j, a in detail.ages_s[i].items()}, overruns=extras.overruns,
        compute_ms=extras.compute_ms, published=published, rejected=extras.rejected[i],
        estimator=coord.table.estimator.kind, transmit_mode=coord.transmitter.policy.mode,
        sent=bool(rows.sent[i]), packets_sent=detail.packets_sent[i],
        packets_refused=detail.packets_refused[i], late_ms=extras.late_ms,
        plant_alive=extras.plant_alive, mavlink=extras.link)
