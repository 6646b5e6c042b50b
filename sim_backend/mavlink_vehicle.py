"""The Sirene model behind MAVLink 2 (``cpf plant SCENARIO --vehicle ID --mavlink ENDPOINT``).

The simulated vehicle speaks the common dialect as an autopilot would (system id = vehicle id,
component 1, MAV_TYPE_SUBMARINE); its conventions (state in ODOMETRY, normalised force/torque
setpoints) are in ``cpf.mavlink``. Two layers:

- ``VehicleCore``: the vehicle's MAVLink behaviour without I/O. It takes decoded messages with
  the time they arrived and returns what the vehicle answers; the physics is
  ``sim_backend.plant.fast_step`` (pure), the core only holds the vehicle's protocol state
  (armed, held command, failsafe timers, stream schedule, parameters, counters).
- ``sim_backend.mavlink_process.VehicleServer``: the thin I/O loop over a link
  (``cpf.mavlink.open_link``) on a clock, and ``cpf plant --mavlink`` itself.

Streams (default rates, settable with MAV_CMD_SET_MESSAGE_INTERVAL, in vehicle time):
HEARTBEAT 1 Hz, SYS_STATUS 1 Hz, SYSTEM_TIME 1 Hz, ATTITUDE_QUATERNION 10 Hz,
LOCAL_POSITION_NED 10 Hz, GLOBAL_POSITION_INT 5 Hz, SCALED_PRESSURE 2 Hz,
ACTUATOR_CONTROL_TARGET and ODOMETRY at the control rate. GLOBAL_POSITION_INT and
SCALED_PRESSURE come from a geodetic origin of the NED frame (``--origin LAT,LON,ALT``;
``GeodeticOrigin``), the pressure from the depth below the sea surface (0 above it).

Commands (COMMAND_LONG, answered with COMMAND_ACK): COMPONENT_ARM_DISARM, SET_MESSAGE_INTERVAL,
GET_MESSAGE_INTERVAL, REQUEST_MESSAGE, REQUEST_AUTOPILOT_CAPABILITIES; others UNSUPPORTED.
PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET for ``PARAMS``. Setpoints:
SET_ACTUATOR_CONTROL_TARGET (group 0, ``cpf.mavlink``) and MANUAL_CONTROL (ArduSub's pilot
input: x surge, r yaw, s pitch when bit 0 of enabled_extensions is set; each in [-1000, 1000]
of the limit; y and z are unactuated here). Anything that commands (arming, setpoints,
PARAM_SET, SET_MESSAGE_INTERVAL) is taken only from the controller's system id (SYSID_MYGCS)
and setpoints only while armed; every refused or malformed message is counted by reason in
``rejected`` and dropped (SYS_STATUS errors_comm is their total; errors_count1..4: malformed
frames, signing refusals, wrong or other system id, refused setpoints).

Failsafes, timed in link time (below): no accepted setpoint for COM_OF_LOSS_T (default 1 s, as
PX4) -> thrust and torque zero, a STATUSTEXT and system status CRITICAL; the next valid
setpoint resumes (with a STATUSTEXT). No HEARTBEAT from the controller for FS_GCS_TIMEOUT
(default 5 s, as ArduSub) -> disarm (FS_GCS_ENABLE 2, default; 1 warns only; 0 off).

Clocks:
- realtime: vehicle time is wall time x time scale since boot. The plant integrates one RK4
  step per plant period with the held command (as the Zenoh plant); messages that arrived
  during a period are handled at its end; streams, failsafes and time_boot_ms are all on
  vehicle (= link) time. A real vehicle runs from power-on: at rest, zero thrust while
  disarmed.
- lockstep (PX4-SITL-like, the vehicle being the simulator): the vehicle holds the state of
  tick k (t_k = k dt, dt = 1 / control rate) and advances only on a setpoint.
  Handshake: (1) the vehicle sends ACTUATOR_CONTROL_TARGET then ODOMETRY with time_usec =
  round(t_k 1e6); (2) the controller sends SET_ACTUATOR_CONTROL_TARGET with time_usec =
  round(t_k 1e6) for that tick (MANUAL_CONTROL, which has no time, counts for the current
  tick); (3) the vehicle integrates over dt with it held (the plant's sub-steps), k := k + 1,
  and answers with the streams due in vehicle time, then ACTUATOR_CONTROL_TARGET (what acted
  over the period, stamped t_{k+1}) and ODOMETRY of tick k+1. A setpoint for tick k - 1 is a
  retransmission (its answer was lost): the vehicle repeats the answer and does not step.
  Any other tick is refused (``wrong_tick``). While no setpoint comes the vehicle repeats
  HEARTBEAT and the state of tick k every 0.5 s of wall time, so a late or restarted
  controller finds it. Failsafe timers run on wall time (link time), vehicle time only moves
  with setpoints. The vehicle exits after the mission's last tick.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from cpf import mavlink as cm
from cpf.errors import ConfigError
from cpf.model import quat_to_rot
from cpf.vehicle import VehicleParams
from sim_backend.plant import fast_step

mav = cm.mavlink

WGS84_A_M = 6378137.0
WGS84_E2 = 6.69437999014e-3
SEA_WATER_KG_M3 = 1025.0
GRAVITY_M_S2 = 9.81
ATMOSPHERE_HPA = 1013.25
STATUSTEXT_CHARS = 50
IDLE_BEACON_S = 0.5          # lockstep: repeat the state while waiting [s, wall]


@dataclass(frozen=True)
class GeodeticOrigin:
    """Where the NED origin of the scenario is: WGS84 latitude, longitude [deg] and altitude
    above mean sea level [m] (negative: below the surface). Default: 50 m deep off Lisbon."""

    lat_deg: float = 38.6600
    lon_deg: float = -9.3300
    alt_m: float = -50.0

    @classmethod
    def parse(cls, text: str) -> GeodeticOrigin:
        try:
            lat, lon, alt = (float(a) for a in text.split(","))
        except ValueError:
            raise ConfigError(f"--origin {text!r}: expected LAT,LON,ALT (degrees, degrees, "
                              f"metres above sea level)") from None
        if not (abs(lat) < 89.0 and abs(lon) <= 180.0 and math.isfinite(alt)):
            raise ConfigError(f"--origin {text!r}: latitude within +-89 deg, longitude "
                              f"within +-180 deg, finite altitude")
        return cls(lat, lon, alt)


def ned_to_geodetic(p_ned_m: np.ndarray, origin: GeodeticOrigin) -> tuple[float, float, float]:
    """Flat-earth (local tangent plane) NED [m] -> latitude, longitude [deg], altitude [m],
    with WGS84's meridian and prime-vertical radii at the origin (good to mm over km)."""
    s = math.sin(math.radians(origin.lat_deg))
    den = 1.0 - WGS84_E2 * s * s
    r_n = WGS84_A_M / math.sqrt(den)                     # prime vertical radius [m]
    r_m = WGS84_A_M * (1.0 - WGS84_E2) / den ** 1.5      # meridian radius [m]
    lat = origin.lat_deg + math.degrees(p_ned_m[0] / r_m)
    lon = origin.lon_deg + math.degrees(p_ned_m[1] / (r_n * math.cos(math.radians(origin.lat_deg))))
    return lat, lon, origin.alt_m - p_ned_m[2]


def pressure_hpa(depth_m: float, g_m_s2: float) -> float:
    """Absolute pressure [hPa] at depth_m below the surface (0 above it), sea water."""
    return ATMOSPHERE_HPA + SEA_WATER_KG_M3 * g_m_s2 * max(0.0, depth_m) / 100.0


@dataclass(frozen=True)
class ParamSpec:
    default: float
    lo: float
    hi: float
    integer: bool
    doc: str


#: Failsafe and control parameters (PX4 / ArduSub names).
PARAMS: dict[str, ParamSpec] = {
    "COM_OF_LOSS_T": ParamSpec(1.0, 0.05, 60.0, False, "setpoint timeout [s] -> zero thrust"),
    "FS_GCS_TIMEOUT": ParamSpec(5.0, 0.1, 120.0, False, "controller heartbeat timeout [s]"),
    "FS_GCS_ENABLE": ParamSpec(2, 0, 2, True, "0 off, 1 warn, 2 disarm on heartbeat loss"),
    "SYSID_MYGCS": ParamSpec(cm.DEFAULT_CONTROLLER_SYSID, 1, 255, True,
                             "the only system id whose commands are taken"),
}

STREAM_DEFAULT_HZ = {           # order: ACTUATOR_CONTROL_TARGET, then ODOMETRY, last
    mav.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    mav.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    mav.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
    mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 10.0,
    mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 10.0,
    mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 5.0,
    mav.MAVLINK_MSG_ID_SCALED_PRESSURE: 2.0,
    mav.MAVLINK_MSG_ID_ACTUATOR_CONTROL_TARGET: None,     # None: the control rate
    mav.MAVLINK_MSG_ID_ODOMETRY: None,
}
HANDSHAKE = (mav.MAVLINK_MSG_ID_ACTUATOR_CONTROL_TARGET, mav.MAVLINK_MSG_ID_ODOMETRY)
REQUESTABLE = set(STREAM_DEFAULT_HZ) | {mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION}
INT16_MAX = 32767


class VehicleCore:
    """One MAVLink vehicle without I/O: ``handle`` a message, check ``failsafes``, ``step``
    the plant (realtime), take the ``due`` streams. Times: ``t_link`` is the time the failsafes
    and heartbeats are measured in (vehicle time in realtime, wall time in lockstep)."""

    def __init__(self, vehicle_id: int, x0: np.ndarray, params: VehicleParams, *,
                 dt_control_s: float, substeps: int, lockstep: bool,
                 controller_sysid: int = cm.DEFAULT_CONTROLLER_SYSID,
                 origin: GeodeticOrigin = GeodeticOrigin(),
                 unix_time: Callable[[], float] = time.time,
                 rejected: Counter | None = None) -> None:
        self.vid = int(vehicle_id)
        self.params = params
        self.u_max = params.u_max
        self.dt = float(dt_control_s)
        self.substeps = int(substeps)
        self.lockstep = lockstep
        self.origin = origin
        self.unix_time = unix_time
        self.x = np.array(x0, dtype=float).reshape(1, 13)
        self.t_s = 0.0                      # vehicle time [s]
        self.k = 0                          # lockstep tick
        self.u_hold = np.zeros(3)           # the command held [N, N m, N m]
        self.u_applied = np.zeros(3)        # what acted over the last step (saturated)
        self.armed = False
        self.sp_failsafe = False
        self.gcs_warned = False
        self.t_last_sp = 0.0
        self.t_last_gcs = 0.0
        self.values = {name: float(spec.default) for name, spec in PARAMS.items()}
        self.values["SYSID_MYGCS"] = float(controller_sysid)
        self.interval_s: dict[int, float] = {m: self._default_interval(m) for m in STREAM_DEFAULT_HZ}
        self.next_due: dict[int, float] = {m: 0.0 for m in STREAM_DEFAULT_HZ}
        self.rejected: Counter = Counter() if rejected is None else rejected
        self.setpoints = 0                  # accepted setpoints
        self.statustexts: list[str] = []    # every STATUSTEXT sent, for logs and tests

    # -- parameters and small helpers ---------------------------------------------------------
    @property
    def controller_sysid(self) -> int:
        return int(self.values["SYSID_MYGCS"])

    def _default_interval(self, msgid: int) -> float:
        hz = STREAM_DEFAULT_HZ[msgid]
        return self.dt if hz is None else 1.0 / hz

    def _refuse(self, reason: str) -> list:
        self.rejected[reason] += 1
        return []

    def _text(self, severity: int, text: str) -> mav.MAVLink_statustext_message:
        self.statustexts.append(text)
        return mav.MAVLink_statustext_message(severity, text[:STATUSTEXT_CHARS].encode())

    def _for_us(self, target_system: int, target_component: int) -> bool:
        return target_system == self.vid and target_component in (0, cm.VEHICLE_COMPID)

    # -- inputs ------------------------------------------------------------------------------
    def handle(self, msg, t_link: float) -> list:
        """The vehicle's answer to one accepted (well-formed, correctly signed) message."""
        kind = msg.get_type()
        src = msg.get_srcSystem()
        if kind == "HEARTBEAT":
            if src == self.controller_sysid:
                self.t_last_gcs = t_link
                if self.gcs_warned:
                    self.gcs_warned = False
                    return [self._text(mav.MAV_SEVERITY_INFO, "controller heartbeat back")]
            return []
        if kind == "COMMAND_LONG":
            if not self._for_us(msg.target_system, msg.target_component):
                return self._refuse("other_target")
            return self._command(msg, src, t_link)
        if kind in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"):
            if not self._for_us(msg.target_system, msg.target_component):
                return self._refuse("other_target")
            if kind == "PARAM_SET" and src != self.controller_sysid:
                return self._refuse("wrong_sysid")
            return self._param(msg)
        if kind == "SET_ACTUATOR_CONTROL_TARGET":
            if not self._for_us(msg.target_system, msg.target_component):
                return self._refuse("other_target")
            if src != self.controller_sysid:
                return self._refuse("wrong_sysid")
            if msg.group_mlx != 0:
                return self._refuse("bad_group")
            c = np.array(msg.controls, dtype=float)
            if c.shape != (8,) or not np.all(np.isfinite(c)):
                return self._refuse("non_finite_setpoint")
            if np.any(np.abs(c) > 1.0):
                return self._refuse("out_of_range_setpoint")
            return self._setpoint(cm.u_from_controls(c, self.u_max), t_link, msg.time_usec)
        if kind == "MANUAL_CONTROL":
            if msg.target != self.vid:
                return self._refuse("other_target")
            if src != self.controller_sysid:
                return self._refuse("wrong_sysid")
            axes = [0 if a == INT16_MAX else a for a in (msg.x, msg.y, msg.z, msg.r, msg.s)]
            if any(abs(a) > 1000 for a in axes):
                return self._refuse("out_of_range_setpoint")
            pitch = axes[4] if msg.enabled_extensions & 1 else 0
            u = np.array([axes[0], pitch, axes[3]], dtype=float) / 1000.0 * self.u_max
            return self._setpoint(u, t_link, None)
        return []                            # other traffic on a shared link: not for us

    def _setpoint(self, u: np.ndarray, t_link: float, time_usec: int | None) -> list:
        if not self.armed:
            return self._refuse("not_armed")
        out = []
        if self.lockstep and time_usec is not None:
            tick = int(round(time_usec * 1e-6 / self.dt))
            if cm.usec(tick * self.dt) != time_usec:
                return self._refuse("wrong_tick")
            if tick == self.k - 1:
                self.rejected["repeated_tick"] += 1
                self.t_last_sp = t_link
                return self.handshake()
            if tick != self.k:
                return self._refuse("wrong_tick")
        self.t_last_sp = t_link
        self.setpoints += 1
        if self.sp_failsafe:
            self.sp_failsafe = False
            out.append(self._text(mav.MAV_SEVERITY_INFO, "setpoints resumed"))
        self.u_hold = u
        if self.lockstep:
            self.x, u_app = fast_step(self.x, self.u_hold[None, :], self.dt, self.substeps, self.params)
            self.u_applied = u_app[0]
            self.k += 1
            self.t_s = self.k * self.dt
            out += self.due(self.t_s, skip=HANDSHAKE) + self.handshake()
        return out

    def _command(self, msg, src: int, t_link: float) -> list:
        cmd = msg.command

        def ack(result: int) -> list:
            return [mav.MAVLink_command_ack_message(cmd, result, 0, 0, src, msg.get_srcComponent())]

        if cmd in (mav.MAV_CMD_REQUEST_MESSAGE, mav.MAV_CMD_GET_MESSAGE_INTERVAL,
                   mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES):
            msgid = (mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION
                     if cmd == mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES else _as_int(msg.param1))
            if cmd == mav.MAV_CMD_GET_MESSAGE_INTERVAL:
                if msgid not in self.interval_s:
                    return ack(mav.MAV_RESULT_DENIED)
                iv = self.interval_s[msgid]
                return ack(mav.MAV_RESULT_ACCEPTED) + [mav.MAVLink_message_interval_message(
                    msgid, -1 if iv <= 0 else cm.usec(iv))]
            if msgid not in REQUESTABLE:
                return ack(mav.MAV_RESULT_DENIED)
            return ack(mav.MAV_RESULT_ACCEPTED) + [self.message(msgid)]
        if src != self.controller_sysid:
            return self._refuse("wrong_sysid")
        if cmd == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            if msg.param1 == 1.0:
                out = ack(mav.MAV_RESULT_ACCEPTED)
                if not self.armed:
                    self.armed, self.sp_failsafe, self.gcs_warned = True, False, False
                    self.u_hold = np.zeros(3)
                    self.t_last_sp = self.t_last_gcs = t_link
                    out.append(self._text(mav.MAV_SEVERITY_INFO, "armed"))
                return out
            if msg.param1 == 0.0:
                return ack(mav.MAV_RESULT_ACCEPTED) + self._disarm("disarmed by the controller")
            return ack(mav.MAV_RESULT_DENIED)
        if cmd == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            msgid, iv_us = _as_int(msg.param1), msg.param2
            if (msgid not in self.interval_s or not math.isfinite(iv_us) or (iv_us < 0 and iv_us != -1)
                    or iv_us > 2**31 - 1):                # MESSAGE_INTERVAL's int32 [us]
                return ack(mav.MAV_RESULT_DENIED)
            if iv_us == 0:
                iv = self._default_interval(msgid)
            elif iv_us == -1:
                iv = 0.0                       # 0: off
            else:
                iv = iv_us * 1e-6
            self.interval_s[msgid] = iv
            self.next_due[msgid] = self.t_s
            return ack(mav.MAV_RESULT_ACCEPTED)
        return ack(mav.MAV_RESULT_UNSUPPORTED)

    def _param(self, msg) -> list:
        names = list(PARAMS)
        kind = msg.get_type()
        if kind == "PARAM_REQUEST_LIST":
            return [self._param_value(n) for n in names]
        pid = _param_id(msg.param_id)
        if kind == "PARAM_REQUEST_READ":
            if msg.param_index >= 0:
                return ([self._param_value(names[msg.param_index])]
                        if msg.param_index < len(names) else self._refuse("unknown_param"))
            return [self._param_value(pid)] if pid in PARAMS else self._refuse("unknown_param")
        if pid not in PARAMS:
            return self._refuse("unknown_param")
        spec, value = PARAMS[pid], float(msg.param_value)
        if (not math.isfinite(value) or not spec.lo <= value <= spec.hi
                or (spec.integer and value != int(value))):
            self.rejected["bad_param_value"] += 1
            return [self._param_value(pid),
                    self._text(mav.MAV_SEVERITY_WARNING, f"{pid}: {value:g} outside "
                                                         f"[{spec.lo:g}, {spec.hi:g}]")]
        self.values[pid] = value
        return [self._param_value(pid)]

    def _param_value(self, name: str):
        spec = PARAMS[name]
        kind = mav.MAV_PARAM_TYPE_INT32 if spec.integer else mav.MAV_PARAM_TYPE_REAL32
        return mav.MAVLink_param_value_message(name.encode(), self.values[name], kind,
                                               len(PARAMS), list(PARAMS).index(name))

    def _disarm(self, why: str, severity: int = mav.MAV_SEVERITY_INFO) -> list:
        if not self.armed:
            return []
        self.armed, self.sp_failsafe = False, False
        self.u_hold = np.zeros(3)
        return [self._text(severity, why)]

    def failsafes(self, t_link: float) -> list:
        """Check the failsafes at t_link; return the STATUSTEXTs of what tripped."""
        if not self.armed:
            return []
        out = []
        gcs_timeout = self.values["FS_GCS_TIMEOUT"]
        if self.values["FS_GCS_ENABLE"] > 0 and t_link - self.t_last_gcs > gcs_timeout:
            if self.values["FS_GCS_ENABLE"] == 2:
                return self._disarm(f"failsafe: no controller heartbeat {gcs_timeout:g} s: disarmed",
                                    mav.MAV_SEVERITY_CRITICAL)
            if not self.gcs_warned:
                self.gcs_warned = True
                out.append(self._text(mav.MAV_SEVERITY_WARNING,
                                      f"no controller heartbeat for {gcs_timeout:g} s"))
        sp_timeout = self.values["COM_OF_LOSS_T"]
        if not self.sp_failsafe and t_link - self.t_last_sp > sp_timeout:
            self.sp_failsafe = True
            self.u_hold = np.zeros(3)
            out.append(self._text(mav.MAV_SEVERITY_CRITICAL,
                                  f"failsafe: no setpoint {sp_timeout:g} s: zero thrust"))
        return out

    # -- physics and outputs ------------------------------------------------------------------
    def step(self, dt_s: float) -> None:
        """Realtime: integrate one plant period dt_s [s] with the held command (one RK4 step)."""
        self.x, u_app = fast_step(self.x, self.u_hold[None, :], dt_s, 1, self.params)
        self.u_applied = u_app[0]
        self.t_s += dt_s

    def handshake(self) -> list:
        return [self.message(m) for m in HANDSHAKE]

    def due(self, t_s: float, skip: tuple[int, ...] = ()) -> list:
        """The stream messages due at vehicle time t_s [s] (their schedules advance)."""
        out = []
        eps = 1e-9
        for msgid, iv in self.interval_s.items():
            if iv <= 0 or t_s + eps < self.next_due[msgid]:
                continue
            nxt = self.next_due[msgid] + iv
            self.next_due[msgid] = nxt if nxt > t_s + eps else t_s + iv
            if msgid not in skip:
                out.append(self.message(msgid))
        return out

    def status(self) -> int:
        if not self.armed:
            return mav.MAV_STATE_STANDBY
        return mav.MAV_STATE_CRITICAL if self.sp_failsafe else mav.MAV_STATE_ACTIVE

    def message(self, msgid: int):
        """The message msgid of the vehicle's current state."""
        x, t = self.x[0], self.t_s
        ms = int(t * 1000) & 0xFFFFFFFF
        if msgid == mav.MAVLINK_MSG_ID_HEARTBEAT:
            mode = mav.MAV_MODE_FLAG_GUIDED_ENABLED | (mav.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
            return mav.MAVLink_heartbeat_message(mav.MAV_TYPE_SUBMARINE, mav.MAV_AUTOPILOT_GENERIC,
                                                 mode, 0, self.status(), 3)
        if msgid == mav.MAVLINK_MSG_ID_ODOMETRY:
            nan21 = [float("nan")] + [0.0] * 20
            return mav.MAVLink_odometry_message(
                cm.usec(t), mav.MAV_FRAME_LOCAL_NED, mav.MAV_FRAME_BODY_FRD,
                pose_covariance=nan21, velocity_covariance=nan21, reset_counter=0,
                estimator_type=mav.MAV_ESTIMATOR_TYPE_AUTOPILOT, quality=100,
                **cm.odometry_fields(x))
        if msgid == mav.MAVLINK_MSG_ID_ACTUATOR_CONTROL_TARGET:
            return mav.MAVLink_actuator_control_target_message(
                cm.usec(t), 0, cm.controls_from_u(self.u_applied, self.u_max))
        if msgid == mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION:
            return mav.MAVLink_attitude_quaternion_message(ms, *x[3:7], *x[10:13], [0.0] * 4)
        R = quat_to_rot(x[None, 3:7])[0]
        v_ned = R @ x[7:10]
        if msgid == mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            return mav.MAVLink_local_position_ned_message(ms, *x[0:3], *v_ned)
        if msgid == mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            lat, lon, alt = ned_to_geodetic(x[0:3], self.origin)
            hdg = int(round(math.degrees(math.atan2(R[1, 0], R[0, 0])) % 360.0 * 100)) % 36000
            cm_s = [int(np.clip(round(a * 100), -32767, 32767)) for a in v_ned]
            return mav.MAVLink_global_position_int_message(
                ms, int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000)),
                int(round(-x[2] * 1000)), *cm_s, hdg)
        if msgid == mav.MAVLINK_MSG_ID_SCALED_PRESSURE:
            depth = -ned_to_geodetic(x[0:3], self.origin)[2]
            return mav.MAVLink_scaled_pressure_message(ms, pressure_hpa(depth, GRAVITY_M_S2), 0.0,
                                                       1500, 0)
        if msgid == mav.MAVLINK_MSG_ID_SYS_STATUS:
            sensors = (mav.MAV_SYS_STATUS_SENSOR_3D_GYRO | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                       | mav.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | mav.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS)
            r = self.rejected
            groups = (("bad_crc", "bad_frame", "truncated", "unknown_id", "parse_error"),
                      ("unsigned", "bad_signature", "replay"), ("wrong_sysid", "other_target"),
                      ("non_finite_setpoint", "out_of_range_setpoint", "not_armed", "wrong_tick",
                       "bad_group"))
            counts = [min(65535, sum(r[k] for k in g)) for g in groups]
            return mav.MAVLink_sys_status_message(sensors, sensors, sensors, 0, 65535, -1, -1, 0,
                                                  min(65535, sum(r.values())), *counts)
        if msgid == mav.MAVLINK_MSG_ID_SYSTEM_TIME:
            return mav.MAVLink_system_time_message(int(self.unix_time() * 1e6), ms)
        if msgid == mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            caps = mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
            return mav.MAVLink_autopilot_version_message(caps, 0, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8,
                                                         0, 0, self.vid, [0] * 18)
        raise ValueError(f"message {msgid}: not one the vehicle sends")


def _as_int(value: float) -> int:
    return int(value) if math.isfinite(value) and value == int(value) else -1


def _param_id(raw) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).rstrip("\x00")
