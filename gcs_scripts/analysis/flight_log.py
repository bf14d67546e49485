"""``flight.ulg``: a run directory as a PX4 log, for Flight Review, PlotJuggler and pyulog.

The topics carry PX4's names, fields and frames where PX4 has the quantity (world NED, body
FRD, quaternions FRD->NED as w, x, y, z; PX4's float32 where PX4 logs float), each sample
stamped with the record's simulation time ``t_us``, at the rate of the stream it comes from
(1 kHz for the truth, the references and the controls):

- from ``state``: ``vehicle_local_position``, ``vehicle_global_position`` (at 10 Hz, for the
  map), ``vehicle_attitude``,
  ``vehicle_angular_velocity``, and ours, ``morphquad_arms`` (measured arm angles) and
  ``morphquad_rotors`` (measured rotor speeds);
- from ``reference``: ``vehicle_local_position_setpoint``, ``actuator_servos`` (the arm set
  points on the servo travel, -1..1), ``vehicle_status`` (at each change of mode or arming
  and at 10 Hz) and ours, ``morphquad_configuration`` (target configuration, arm set points);
- from ``control``: ``vehicle_attitude_setpoint``, ``actuator_motors`` (rotor speed commands
  over the highest rotor speed) and ours, ``morphquad_control`` (U1..U4, the virtual controls,
  servo voltages, saturation flags);
- ours from ``estimate`` and ``timing``: ``morphquad_estimate``, ``morphquad_timing``;
- the on-board parameters of the manifest as parameters, the events as logged messages.

Our own topics keep the records' float64. PX4 has no acceleration truth in our streams:
``vehicle_local_position.ax..az`` are the change of the true velocity over the tick.
"""

from __future__ import annotations

import functools
import math
import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
from numba import njit, types

from autopilot import wire
from autopilot.airframe import Airframe
from autopilot.frames import (
    ENU_TO_NED,
    FRD_TO_FLU,
    W_EULER,
    W_LEN,
    W_POS,
    W_QUAT,
    W_RATES,
    W_VEL,
    TangentPlane,
    wire_snapshot,
)
from gcs_scripts.analysis.ulog import LogMessage, Topic, TopicSamples, write_ulog
from gcs_scripts.runs import rundir

ULOG_NAME = "flight.ulg"
#: ``vehicle_status`` is logged at every change and at this interval otherwise.
STATUS_INTERVAL_US = 100_000
#: ``vehicle_global_position`` (for the map of Flight Review) is logged at this interval.
GLOBAL_INTERVAL_US = 100_000

_U64, _F, _D, _U8, _B = "uint64_t", "float", "double", "uint8_t", "bool"


def _topic(name: str, *fields: tuple[str, str, int] | tuple[str, str]) -> Topic:
    return Topic(name, ((_U64, "timestamp", 0), *((f[0], f[1], f[2] if len(f) > 2 else 0)
                                                    for f in fields)))


LOCAL_POSITION = _topic(
    "vehicle_local_position", (_U64, "timestamp_sample"),
    (_B, "xy_valid"), (_B, "z_valid"), (_B, "v_xy_valid"), (_B, "v_z_valid"),
    (_F, "x"), (_F, "y"), (_F, "z"), (_F, "vx"), (_F, "vy"), (_F, "vz"), (_F, "z_deriv"),
    (_F, "ax"), (_F, "ay"), (_F, "az"), (_F, "heading"), (_B, "heading_good_for_control"),
    (_B, "xy_global"), (_B, "z_global"), (_U64, "ref_timestamp"),
    (_D, "ref_lat"), (_D, "ref_lon"), (_F, "ref_alt"),
    (_F, "eph"), (_F, "epv"), (_F, "evh"), (_F, "evv"),
)
GLOBAL_POSITION = _topic("vehicle_global_position", (_U64, "timestamp_sample"), (_D, "lat"),
                        (_D, "lon"), (_F, "alt"), (_F, "eph"), (_F, "epv"),
                        (_B, "lat_lon_valid"), (_B, "alt_valid"))
ATTITUDE = _topic("vehicle_attitude", (_U64, "timestamp_sample"), (_F, "q", 4),
                  (_F, "delta_q_reset", 4), (_U8, "quat_reset_counter"))
ANGULAR_VELOCITY = _topic("vehicle_angular_velocity", (_U64, "timestamp_sample"),
                          (_F, "xyz", 3), (_F, "xyz_derivative", 3))
ARMS = _topic("morphquad_arms", (_D, "sigma", 4))
ROTORS = _topic("morphquad_rotors", (_D, "omega", 4))
LOCAL_POSITION_SETPOINT = _topic(
    "vehicle_local_position_setpoint", (_F, "x"), (_F, "y"), (_F, "z"), (_F, "vx"), (_F, "vy"),
    (_F, "vz"), (_F, "acceleration", 3), (_F, "yaw"), (_F, "yawspeed"),
)
SERVOS = _topic("actuator_servos", (_U64, "timestamp_sample"), (_F, "control", 8))
STATUS = _topic("vehicle_status", (_U8, "nav_state"), (_U8, "arming_state"),
                (_U8, "vehicle_type"), (_U8, "system_id"), (_U8, "component_id"))
CONFIGURATION = _topic("morphquad_configuration", (_U8, "configuration"), (_U8, "main_mode"),
                       (_U8, "sub_mode"), (_D, "sigma_setpoint", 4))
ATTITUDE_SETPOINT = _topic("vehicle_attitude_setpoint", (_F, "roll_body"), (_F, "pitch_body"),
                           (_F, "yaw_body"), (_F, "q_d", 4))
MOTORS = _topic("actuator_motors", (_U64, "timestamp_sample"), ("uint16_t", "reversible_flags"),
                (_F, "control", 12))
CONTROL = _topic("morphquad_control", (_D, "u", 4), (_D, "ux"), (_D, "uy"),
                 (_D, "omega_cmd", 4), (_D, "servo_voltage", 4), (_U8, "saturation"))
ESTIMATE = _topic("morphquad_estimate", (_D, "correction", 6), (_D, "integral", 6))
TIMING = _topic("morphquad_timing", ("int64_t", "lag_us"), ("uint32_t", "overruns"),
                (_F, "step_us"), (_F, "speed"))

# PX4 vehicle_status constants (msg/VehicleStatus.msg)
ARMING_STATE_DISARMED, ARMING_STATE_ARMED = 1, 2
VEHICLE_TYPE_ROTARY_WING = 1
#: (PX4 main mode, sub mode) -> PX4 nav_state; sub mode None: any.
NAV_STATES: dict[tuple[int, int | None], int] = {
    (wire.PX4_MAIN_MANUAL, None): 0, (wire.PX4_MAIN_ALTCTL, None): 1,
    (wire.PX4_MAIN_POSCTL, wire.PX4_POSCTL_ORBIT): 21, (wire.PX4_MAIN_POSCTL, None): 2,
    (wire.PX4_MAIN_AUTO, wire.PX4_AUTO_MISSION): 3, (wire.PX4_MAIN_AUTO, wire.PX4_AUTO_LOITER): 4,
    (wire.PX4_MAIN_AUTO, wire.PX4_AUTO_READY): 4, (wire.PX4_MAIN_AUTO, wire.PX4_AUTO_RTL): 5,
    (wire.PX4_MAIN_AUTO, wire.PX4_AUTO_TAKEOFF): 17, (wire.PX4_MAIN_AUTO, wire.PX4_AUTO_LAND): 18,
    (wire.PX4_MAIN_ACRO, None): 10, (wire.PX4_MAIN_OFFBOARD, None): 14,
    (wire.PX4_MAIN_STABILIZED, None): 15,
}
#: Severity of the events the record does not grade itself (EVENT_TEXT carries its own).
EVENT_LEVELS = {wire.EVENT_CRASH: 2, wire.EVENT_FOLD_FAILED: 3, wire.EVENT_FAILSAFE: 4}
INFO_LEVEL = 6


def _wire_frames(pos: np.ndarray, vel: np.ndarray, euler: np.ndarray, rates: np.ndarray,
                 enu_to_ned: np.ndarray, frd_to_flu: np.ndarray) -> np.ndarray:
    """``autopilot.frames.wire_snapshot`` of every sample: NED/FRD, quaternions."""
    n = pos.shape[0]
    out = np.empty((n, W_LEN))
    state = np.empty(12)
    for k in range(n):
        for j in range(3):  # element by element: a slice assignment per vector cost 2x
            state[j], state[3 + j] = pos[k, j], vel[k, j]
            state[6 + j], state[9 + j] = euler[k, j], rates[k, j]
        wire_snapshot(state, enu_to_ned, frd_to_flu, out[k])
    return out


def wire_frames(pos: np.ndarray, vel: np.ndarray, euler: np.ndarray,
                rates: np.ndarray) -> np.ndarray:
    """(n, ``autopilot.frames.W_LEN``) of n samples of ENU/FLU position, velocity, ZYX Euler
    angles and body rates: the same conversion the MAVLink telemetry uses."""
    def c(a: np.ndarray) -> np.ndarray:
        return np.asarray(a, dtype=np.float64).reshape(-1, 3)
    return _compiled_wire_frames()(c(pos), c(vel), c(euler), c(rates), ENU_TO_NED, FRD_TO_FLU)


@functools.cache
def _compiled_wire_frames() -> Callable[..., np.ndarray]:
    """``_wire_frames`` compiled for any (n, 3) float64 samples, strided or not, writable or
    not: one version for all (a record array's fields are read where they are, not copied
    first), loaded on first use (a signature compiles at import: +0.25 s to every command that
    imports this module). nogil: the ULog is written beside the report."""
    columns = types.Array(types.float64, 2, "A", readonly=True)
    signature = types.float64[:, ::1](*[columns] * 6)
    return njit(signature, cache=True, nogil=True)(_wire_frames)


def _fill(topic: Topic, t_us: np.ndarray, **columns: object) -> TopicSamples:
    """A topic's samples at ``t_us`` (also its ``timestamp_sample``, if it has one)."""
    if "timestamp_sample" in (topic.dtype.names or ()):
        columns = {"timestamp_sample": t_us, **columns}
    return TopicSamples(topic, t_us, columns)


def _derivative(values: np.ndarray, t_us: np.ndarray) -> np.ndarray:
    """Backward difference per second (0 at the first sample)."""
    out = np.zeros_like(values)
    if len(values) > 1:
        dt = np.diff(t_us.astype(np.float64))[:, None] * 1e-6
        with np.errstate(divide="ignore", invalid="ignore"):
            out[1:] = np.where(dt > 0, np.diff(values, axis=0) / np.where(dt > 0, dt, 1), 0.0)
    return out


def _global_position(state: np.ndarray, home: tuple[float, float, float]) -> TopicSamples:
    """The state's position on the map at ``GLOBAL_INTERVAL_US`` (the first sample of each
    interval), through the tangent plane of the MAVLink telemetry."""
    t = state["t_us"]
    keep = np.ones(len(t), bool)
    keep[1:] = np.diff(t // GLOBAL_INTERVAL_US) != 0
    plane = TangentPlane(*home)
    lla = np.array([plane.to_global(*p) for p in state["pos"][keep]]).reshape(-1, 3)
    return _fill(GLOBAL_POSITION, t[keep], lat=lla[:, 0], lon=lla[:, 1], alt=lla[:, 2],
                 lat_lon_valid=True, alt_valid=True)


def _state_topics(state: np.ndarray, home: tuple[float, float, float]) -> list[TopicSamples]:
    t = state["t_us"]
    w = wire_frames(state["pos"], state["vel"], state["euler"], state["rates"])
    acc = _derivative(w[:, W_VEL], t).astype(np.float32)
    px4 = w.astype(np.float32)  # PX4's float fields: one cast of all, then read in place
    pos, vel = px4[:, W_POS], px4[:, W_VEL]
    ref_t = int(t[0]) if len(t) else 0
    local = _fill(
        LOCAL_POSITION, t, xy_valid=True, z_valid=True, v_xy_valid=True, v_z_valid=True,
        x=pos[:, 0], y=pos[:, 1], z=pos[:, 2], vx=vel[:, 0], vy=vel[:, 1], vz=vel[:, 2],
        z_deriv=vel[:, 2], ax=acc[:, 0], ay=acc[:, 1], az=acc[:, 2], heading=px4[:, W_EULER][:, 2],
        heading_good_for_control=True, xy_global=True, z_global=True, ref_timestamp=ref_t,
        ref_lat=home[0], ref_lon=home[1], ref_alt=home[2],
    )
    return [
        local,
        _global_position(state, home),
        _fill(ATTITUDE, t, q=px4[:, W_QUAT]),
        _fill(ANGULAR_VELOCITY, t, xyz=px4[:, W_RATES],
              xyz_derivative=_derivative(w[:, W_RATES], t)),
        _fill(ARMS, t, sigma=state["sigma"]),
        _fill(ROTORS, t, omega=state["omega"]),
    ]


def servo_control(sigma: np.ndarray) -> np.ndarray:
    """Arm angles [rad] on the servo travel, -1..1 (the inverse of ``wire.arm_angle``)."""
    return 2.0 * (sigma - wire.SIGMA_MIN) / (wire.SIGMA_MAX - wire.SIGMA_MIN) - 1.0


def nav_state(main: np.ndarray, sub: np.ndarray) -> np.ndarray:
    """PX4's nav_state of (main, sub) modes (0, manual, for a mode PX4 does not have)."""
    out = np.zeros(len(main), np.uint8)
    for (m, s), value in sorted(NAV_STATES.items(), key=lambda kv: kv[0][1] is not None):
        hit = main == m if s is None else (main == m) & (sub == s)
        out[hit] = value  # specific sub modes are applied last and win
    return out


def _armed(events: np.ndarray, t_us: np.ndarray) -> np.ndarray:
    """Armed at each time, from the arming events (disarmed before the first one)."""
    arming = events[events["kind"] == wire.EVENT_ARMING]
    if not len(arming):
        return np.zeros(len(t_us), bool)
    k = np.searchsorted(arming["t_us"], t_us, side="right") - 1
    return np.where(k >= 0, arming["value"][np.maximum(k, 0)] > 0.5, False)


def _reference_topics(ref: np.ndarray, events: np.ndarray, sysid: int) -> list[TopicSamples]:
    t = ref["t_us"]
    n = len(t)
    zeros = np.zeros((n, 3))
    w = wire_frames(ref["pos"], ref["vel"], np.column_stack([zeros[:, :2], ref["yaw"]]), zeros)
    # not through BLAS: its threads spin beside the report (10-25 ms of CPU for 60 s)
    acc = np.einsum("ij,kj->ik", ref["acc"], ENU_TO_NED)
    yawspeed = ref["yaw_rate"] * ENU_TO_NED[2, 2]
    servos = np.full((n, 8), np.nan, np.float32)  # PX4's float (as every float field below)
    servos[:, :4] = servo_control(ref["sigma"])
    nav = nav_state(ref["mode"].astype(int), ref["sub_mode"].astype(int))
    arming = np.where(_armed(events, t), ARMING_STATE_ARMED, ARMING_STATE_DISARMED)
    changed = np.ones(n, bool)
    changed[1:] = (np.diff(nav.astype(int)) != 0) | (np.diff(arming) != 0)
    tick = t // STATUS_INTERVAL_US
    changed[1:] |= np.diff(tick) != 0
    px4 = w.astype(np.float32)
    pos, vel = px4[:, W_POS], px4[:, W_VEL]
    return [
        _fill(
            LOCAL_POSITION_SETPOINT, t, x=pos[:, 0], y=pos[:, 1], z=pos[:, 2], vx=vel[:, 0],
            vy=vel[:, 1], vz=vel[:, 2], acceleration=acc, yaw=px4[:, W_EULER][:, 2],
            yawspeed=yawspeed),
        _fill(SERVOS, t, control=servos),
        _fill(STATUS, t[changed], nav_state=nav[changed], arming_state=arming[changed],
              vehicle_type=VEHICLE_TYPE_ROTARY_WING, system_id=sysid, component_id=1),
        _fill(CONFIGURATION, t, configuration=ref["config"], main_mode=ref["mode"],
              sub_mode=ref["sub_mode"], sigma_setpoint=ref["sigma"]),
    ]


def _control_topics(ctl: np.ndarray, omega_max: float) -> list[TopicSamples]:
    t = ctl["t_us"]
    zeros = np.zeros((len(t), 3))
    w = wire_frames(zeros, zeros, ctl["att_d"], zeros)
    motors = np.full((len(t), 12), np.nan, np.float32)  # NaN: no such motor
    motors[:, :4] = ctl["omega_cmd"] / omega_max
    px4 = w.astype(np.float32)
    euler = px4[:, W_EULER]
    return [
        _fill(ATTITUDE_SETPOINT, t, roll_body=euler[:, 0], pitch_body=euler[:, 1],
              yaw_body=euler[:, 2], q_d=px4[:, W_QUAT]),
        _fill(MOTORS, t, control=motors),
        _fill(CONTROL, t, u=ctl["u"], ux=ctl["ux"], uy=ctl["uy"], omega_cmd=ctl["omega_cmd"],
              servo_voltage=ctl["servo_v"], saturation=ctl["saturation"]),
    ]


def log_messages(events: np.ndarray) -> list[LogMessage]:
    """The events as logged messages, graded as the operator sees them."""
    out = []
    for ev in events:
        kind = int(ev["kind"])
        if kind == wire.EVENT_TEXT and 0 <= ev["value"] <= 7:
            level = int(ev["value"])
        else:
            level = EVENT_LEVELS.get(kind, INFO_LEVEL)
        text = bytes(ev["text"]).rstrip(b"\0").decode("ascii", "replace")
        out.append(LogMessage(int(ev["t_us"]), level, text))
    return out


def _info(run: rundir.Run) -> dict[str, str | int | float]:
    m = run.manifest
    info: dict[str, str | int | float] = {
        "sys_name": "morphquad", "ver_hw": "SITL", "ver_sw": str(m.get("version", "unknown")),
        "sys_toolchain": "morphquad", "time_ref_utc": 0,
    }
    for key in ("kind", "scenario", "controller", "created"):
        if m.get(key) is not None:
            info[f"morphquad_{key}"] = str(m[key])
    return info


def _topics(run: rundir.Run) -> list[TopicSamples]:
    m = run.manifest
    home = tuple(m.get("home") or wire.DEFAULT_HOME)
    sysid = int(m.get("sysid") or 1)
    omega_max = float((m.get("sim_config") or {}).get("airframe", {}).get("omega_max")
                      or Airframe().omega_max)
    events = run.stream("event") if "event" in run.dtypes else np.zeros(0, wire.RECORDS["event"])
    groups: list[Callable[[], list[TopicSamples]]] = []
    if "state" in run.dtypes:
        state = run.stream("state")
        groups.append(lambda: _state_topics(state, home))  # type: ignore[arg-type]
    if "reference" in run.dtypes:
        ref = run.stream("reference")
        groups.append(lambda: _reference_topics(ref, events, sysid))
    if "control" in run.dtypes:
        ctl = run.stream("control")
        groups.append(lambda: _control_topics(ctl, omega_max))
    # the three streams' topics side by side: their frame conversion and numpy work release
    # the GIL, so the second core takes a share once the report beside the ULog is done
    with ThreadPoolExecutor(max_workers=max(1, len(groups))) as pool:
        topics = [t for group in [pool.submit(g) for g in groups] for t in group.result()]
    if "estimate" in run.dtypes:
        est = run.stream("estimate")
        topics.append(_fill(ESTIMATE, est["t_us"], correction=est["correction"],
                            integral=est["integral"]))
    if "timing" in run.dtypes and len(run.stream("timing")):
        tim = run.stream("timing")
        topics.append(_fill(TIMING, tim["t_us"], lag_us=tim["lag_us"], overruns=tim["overruns"],
                            step_us=tim["step_us"], speed=tim["speed"]))
    return [samples for samples in topics if len(samples.t_us)]


def write_flight_log(run_dir: str | os.PathLike | rundir.Run,
                     path: str | os.PathLike | None = None) -> Path:
    """Write the ULog of a run directory, or of a ``Run`` already open (default
    ``<run_dir>/flight.ulg``); returns its path. Raises ``RunDirError`` for a directory the
    run-directory reader refuses."""
    run = run_dir if isinstance(run_dir, rundir.Run) else rundir.open_run(run_dir, require=())
    params = {str(k): float(v) for k, v in (run.manifest.get("parameters") or {}).items()
              if isinstance(v, int | float) and math.isfinite(v)}
    events = run.stream("event") if "event" in run.dtypes else np.zeros(0, wire.RECORDS["event"])
    return write_ulog(path or run.path / ULOG_NAME, _topics(run), info=_info(run),
                      params=params, logs=log_messages(events))
