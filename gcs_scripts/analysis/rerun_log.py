"""Records of the vehicle's streams (state, reference, control, event) turned into a Rerun
recording: the one piece of code behind the live view (``morphquad view``) and the ``.rrd`` of
a run directory (``morphquad report DIR --rerun``).

What a vehicle ``v<sysid>`` looks like in the recording (timeline ``sim_time``, the simulation
clock; no wall-clock timeline):

- ``world``: the paper's world frame, x east, y north, z up (metres from the home);
- ``world/v<N>/body``: the pose of the body frame, origin at the CoG (the state's position),
  attitude from the ZYX Euler angles;
  ``.../body/cog`` the CoG, labelled with the configuration and the flight mode;
  ``.../body/structure`` the structural frame (the centre of the square body: the CoG moves
  inside the frame as the arms fold); ``.../structure/box`` the central body;
  ``.../structure/arm<i>`` each arm's transform at its measured angle, with ``rod``, the
  ``rotor`` disc (10-inch propeller, to scale, coloured by thrust) and ``thrust`` (an arrow
  of 5 cm per newton);
- ``world/v<N>/path`` and ``world/v<N>/reference_path``: the flown and the desired path,
  ``world/v<N>/reference`` the current set point;
- ``plots/<quantity>/v<N>``: time series of the position error, U1, U2..U4, the rotor speeds
  and the arm angles; ``status/v<N>`` the configuration and mode as text; ``events/v<N>`` the
  vehicle's events (mode changes, arm transitions, failsafes, messages).

The 1 kHz input is decimated to rates a viewer keeps up with: the 3-D scene at
``SCENE_HZ`` (50 Hz), the time series at ``SERIES_HZ`` (100 Hz), the paths drawn from points at
``PATH_POINT_HZ`` (10 Hz) and redrawn at ``PATH_REDRAW_HZ`` (2 Hz); the text on every change.

Rerun's usage analytics are switched off for every Rerun process we start
(``analytics_off_environment``).
"""

from __future__ import annotations

import os
from collections.abc import Mapping

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from autopilot import wire
from autopilot.airframe import ARM_ZERO, Airframe, frame_at, servo_joints
from autopilot.frames import quat_from_rot, rot_zyx
from autopilot.modes.base import mode_names

SCENE_HZ = 50
SERIES_HZ = 100
PATH_POINT_HZ = 10
PATH_REDRAW_HZ = 2
TIMELINE = "sim_time"
APPLICATION_ID = "morphquad"

#: Radius of the rotor discs: the 10-inch propellers of the mass split (model-spec §3.1).
PROPELLER_RADIUS_M = 0.127
#: Length of a thrust arrow per newton of rotor thrust.
THRUST_ARROW_M_PER_N = 0.05
_DISC_THICKNESS_M = 0.004
#: PX4 (main, sub) mode -> name, as the vehicle's modes call themselves. Read at import: the
#: live view imports this before it joins the bus, so no sample waits for it.
_MODE_NAMES = mode_names()
_ARM_COLORS = ((230, 80, 60), (60, 170, 90), (60, 120, 230), (220, 180, 40))

#: Rerun's native code (viewer, CLI) sends no usage data when ``CI`` is set, unless
#: ``FORCE_RERUN_ANALYTICS`` forces it (rerun-sdk 0.41's re_analytics; its own switch
#: ``rerun analytics disable`` would change the user's settings for every other use of Rerun).
_ANALYTICS_OFF = {"CI": "1"}
_ANALYTICS_FORCE = "FORCE_RERUN_ANALYTICS"


def analytics_off_environment(base: Mapping[str, str] | None = None) -> dict[str, str]:
    """``base`` (default: this process's environment) with Rerun's analytics switched off: the
    environment of every Rerun process we start."""
    env = dict(os.environ if base is None else base)
    env.pop(_ANALYTICS_FORCE, None)
    env.update(_ANALYTICS_OFF)
    return env


def switch_analytics_off() -> None:
    """Switch Rerun's analytics off for this process and every process it starts."""
    os.environ.pop(_ANALYTICS_FORCE, None)
    os.environ.update(_ANALYTICS_OFF)


def vehicle_name(sysid: int) -> str:
    return f"v{sysid}"


def blueprint(follow_sysid: int | None = None) -> rrb.Blueprint:
    """The layout: the 3-D scene beside the time series, the status and the events; the
    scene's camera follows vehicle ``follow_sysid`` (None: it frames the whole scene)."""
    eye = None
    if follow_sysid is not None:
        eye = rrb.EyeControls3D(kind="Orbital", position=[0.9, -0.9, 0.7], look_target=[0, 0, 0],
                                tracking_entity=f"world/{vehicle_name(follow_sysid)}/body")
    plots = [rrb.TimeSeriesView(origin=f"plots/{q}", name=title) for q, title in _PLOTS.items()]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(origin="world", name="vehicles", eye_controls=eye),
                rrb.Horizontal(
                    rrb.TextDocumentView(origin="status", name="status"),
                    rrb.TextLogView(origin="events", name="events"),
                ),
                row_shares=[4, 1],
            ),
            rrb.Vertical(*plots),
            column_shares=[3, 2],
        ),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline=TIMELINE, play_state="following"),
    )


def new_recording(recording_id: str | None = None) -> rr.RecordingStream:
    """A recording stamped on the simulation clock only (no wall-clock timeline)."""
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id, send_properties=False)
    rec.set_log_time_enabled(False)
    return rec


def log_world(rec: rr.RecordingStream) -> None:
    """The world frame of the paper: x east, y north, z up."""
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)


#: plots/<quantity> -> view title
_PLOTS = {
    "position_error_m": "position error [m]",
    "thrust_u1_n": "U1 thrust [N]",
    "torques_u2_u4_nm": "U2..U4 torques [N m]",
    "rotor_speed_rad_s": "rotor speeds [rad/s]",
    "arm_angle_deg": "arm angles [deg]",
}
_SERIES_NAMES = {
    "position_error_m": ("x", "y", "z"),
    "thrust_u1_n": ("U1",),
    "torques_u2_u4_nm": ("U2", "U3", "U4"),
    "rotor_speed_rad_s": ("rotor 1", "rotor 2", "rotor 3", "rotor 4"),
    "arm_angle_deg": ("arm 1", "arm 2", "arm 3", "arm 4"),
}


class _Decimator:
    """Keeps the first sample of each period of the simulation clock, across batches."""

    def __init__(self, hz: float) -> None:
        self.period_us = int(round(1e6 / hz))
        self.last = -1

    def pick(self, t_us: np.ndarray) -> np.ndarray:
        """Indices of the samples of ``t_us`` (ascending) that open a new period."""
        if t_us.size == 0:
            return np.zeros(0, dtype=np.intp)
        bucket = t_us.astype(np.int64) // self.period_us
        new = np.empty(bucket.size, dtype=bool)
        new[0] = bucket[0] > self.last
        new[1:] = bucket[1:] > bucket[:-1]
        keep = np.flatnonzero(new & (bucket > self.last))
        if keep.size:
            self.last = int(bucket[keep[-1]])
        return keep


def _times(t_us: np.ndarray) -> list[rr.TimeColumn]:
    return [rr.TimeColumn(TIMELINE, duration=t_us.astype(np.int64).astype("timedelta64[us]"))]


def _z_quaternions(angle: np.ndarray) -> np.ndarray:
    """Rotations about z by ``angle`` as Rerun's (x, y, z, w) quaternions."""
    q = np.zeros((angle.size, 4))
    q[:, 2] = np.sin(0.5 * angle)
    q[:, 3] = np.cos(0.5 * angle)
    return q


def _thrust_colors(fraction: np.ndarray) -> np.ndarray:
    """Grey-blue at no thrust to red at full thrust."""
    f = np.clip(fraction, 0.0, 1.0)[:, None]
    low, high = np.array([90, 110, 140]), np.array([240, 40, 30])
    rgb = (low + f * (high - low)).astype(np.uint8)
    return np.hstack([rgb, np.full((rgb.shape[0], 1), 200, np.uint8)])


class _Trail:
    """A path drawn from points taken at PATH_POINT_HZ, redrawn at PATH_REDRAW_HZ; ``None``
    keeps all of it, else only the last ``keep_s`` seconds."""

    def __init__(self, entity: str, color: tuple[int, int, int], keep_s: float | None) -> None:
        self.entity, self.color = entity, color
        self.points = _Decimator(PATH_POINT_HZ)
        self.redraw = _Decimator(PATH_REDRAW_HZ)
        self.keep_us = None if keep_s is None else int(keep_s * 1e6)
        self.t = np.zeros(0, np.int64)
        self.xyz = np.zeros((0, 3))

    def feed(self, rec: rr.RecordingStream, t_us: np.ndarray, pos: np.ndarray) -> None:
        take = self.points.pick(t_us)
        t_new, p_new = t_us[take].astype(np.int64), pos[take]
        for k in self.redraw.pick(t_new):
            t_all = np.concatenate([self.t, t_new[: k + 1]])
            p_all = np.vstack([self.xyz, p_new[: k + 1]])
            if self.keep_us is not None:
                recent = t_all >= t_all[-1] - self.keep_us
                t_all, p_all = t_all[recent], p_all[recent]
            rec.set_time(TIMELINE, duration=np.timedelta64(int(t_all[-1]), "us"))
            rec.log(self.entity, rr.LineStrips3D([p_all], colors=[self.color], radii=0.008))
        self.t = np.concatenate([self.t, t_new])
        self.xyz = np.vstack([self.xyz, p_new])
        if self.keep_us is not None and self.t.size:
            recent = self.t >= self.t[-1] - self.keep_us
            self.t, self.xyz = self.t[recent], self.xyz[recent]


class VehicleLog:
    """Logs one vehicle's records into ``rec``. Feed each topic's records in time order
    (``reference`` before ``state`` for the same stretch of time, so that the position error
    has its set point); each call decimates and sends what it keeps.

    ``trail_s``: how much of the path to draw (None: all of it, for a run directory; the live
    view keeps the last minute). ``airframe``: the geometry drawn (default: the paper's)."""

    def __init__(self, rec: rr.RecordingStream, sysid: int, *, airframe: Airframe | None = None,
                 trail_s: float | None = None) -> None:
        self.rec, self.sysid = rec, sysid
        self.name = vehicle_name(sysid)
        self.airframe = airframe or Airframe()
        self._af_thrust_max = self.airframe.b * self.airframe.omega_max ** 2
        self.root = f"world/{self.name}"
        self._scene = _Decimator(SCENE_HZ)
        self._state_series = _Decimator(SERIES_HZ)
        self._control_series = _Decimator(SERIES_HZ)
        self._reference_point = _Decimator(SCENE_HZ)
        self._path = _Trail(f"{self.root}/path", (250, 250, 250), trail_s)
        self._reference_path = _Trail(f"{self.root}/reference_path", (60, 200, 250), trail_s)
        self._ref_t = np.zeros(0, np.int64)
        self._ref_pos = np.zeros((0, 3))
        self._status: tuple[int, int, int] | None = None
        self._status_text = self.name
        self._log_static()

    # --- static geometry ------------------------------------------------------------------------

    def _log_static(self) -> None:
        af, rec, s = self.airframe, self.rec, f"{self.root}/body/structure"
        rec.log(f"{s}/box", rr.Boxes3D(half_sizes=[[0.5 * af.a, 0.5 * af.a, 0.5 * af.h_body]],
                                       colors=[(150, 150, 160)], fill_mode="solid"), static=True)
        for i in range(4):
            arm = f"{s}/arm{i + 1}"
            rec.log(f"{arm}/rod", rr.LineStrips3D([[[0, 0, 0], [af.d, 0, 0]]], radii=0.006,
                                                  colors=[_ARM_COLORS[i]]), static=True)
            rec.log(f"{arm}/rotor", rr.Cylinders3D(
                lengths=[_DISC_THICKNESS_M], radii=[PROPELLER_RADIUS_M],
                centers=[[af.d, 0, af.h_motor]], fill_mode="solid"), static=True)
        rec.log(f"{self.root}/body/cog", rr.Points3D([[0, 0, 0]], radii=0.012,
                                                    colors=[(255, 255, 255)]), static=True)
        for quantity, names in _SERIES_NAMES.items():
            rec.log(f"plots/{quantity}/{self.name}",
                    rr.SeriesLines(names=[f"{self.name} {n}" for n in names]), static=True)

    # --- the topics -----------------------------------------------------------------------------

    def state(self, records: np.ndarray) -> None:
        """Pose, arms, rotors, path and the state's time series."""
        if records.size == 0:
            return
        t = records["t_us"]
        self._path.feed(self.rec, t, records["pos"])
        scene = records[self._scene.pick(t)]
        if scene.size:
            self._log_scene(scene)
        series = records[self._state_series.pick(t)]
        if series.size:
            self._log_state_series(series)

    def reference(self, records: np.ndarray) -> None:
        """Set point, desired path, configuration and mode."""
        if records.size == 0:
            return
        t = records["t_us"].astype(np.int64)
        self._ref_t = np.concatenate([self._ref_t, t])
        self._ref_pos = np.vstack([self._ref_pos, records["pos"]])
        self._reference_path.feed(self.rec, t, records["pos"])
        point = records[self._reference_point.pick(t)]
        if point.size:
            self.rec.send_columns(f"{self.root}/reference", indexes=_times(point["t_us"]),
                                  columns=rr.Points3D.columns(positions=point["pos"]))
        self._log_status(records)

    def control(self, records: np.ndarray) -> None:
        """U1 and U2..U4 as demanded."""
        keep = records[self._control_series.pick(records["t_us"])] if records.size else records
        if keep.size == 0:
            return
        times, u = _times(keep["t_us"]), keep["u"]
        self.rec.send_columns(f"plots/thrust_u1_n/{self.name}", indexes=times,
                              columns=rr.Scalars.columns(scalars=u[:, 0]))
        self._send_rows(f"plots/torques_u2_u4_nm/{self.name}", times, u[:, 1:])

    def event(self, records: np.ndarray) -> None:
        """Every event, as a line of the event log."""
        if records.size == 0:
            return
        texts = [bytes(x).rstrip(b"\0").decode("ascii", "replace") for x in records["text"]]
        self.rec.send_columns(f"events/{self.name}", indexes=_times(records["t_us"]),
                              columns=rr.TextLog.columns(text=texts))

    # --- helpers --------------------------------------------------------------------------------

    def _send_rows(self, entity: str, times: list[rr.TimeColumn], values: np.ndarray) -> None:
        n, k = values.shape
        columns = rr.Scalars.columns(scalars=values.ravel()).partition([k] * n)
        self.rec.send_columns(entity, indexes=times, columns=columns)

    def _log_scene(self, scene: np.ndarray) -> None:
        af, rec, times = self.airframe, self.rec, _times(scene["t_us"])
        quats = np.array([_xyzw(rot_zyx(*e)) for e in scene["euler"]])
        rec.send_columns(f"{self.root}/body", indexes=times, columns=rr.Transform3D.columns(
            translation=scene["pos"], quaternion=quats))
        sigma = scene["sigma"]
        cogs = np.array([frame_at(s, af)[0] for s in sigma])
        rec.send_columns(f"{self.root}/body/structure", indexes=times,
                         columns=rr.Transform3D.columns(translation=-cogs))
        thrust = af.b * scene["omega"] ** 2
        n, joints = scene.size, servo_joints(af)
        for i in range(4):
            arm = f"{self.root}/body/structure/arm{i + 1}"
            corner = np.tile([joints[i, 0], joints[i, 1], 0.0], (n, 1))
            rec.send_columns(arm, indexes=times, columns=rr.Transform3D.columns(
                translation=corner, quaternion=_z_quaternions(ARM_ZERO[i] + sigma[:, i])))
            rec.send_columns(f"{arm}/rotor", indexes=times, columns=rr.Cylinders3D.columns(
                colors=_thrust_colors(thrust[:, i] / self._af_thrust_max)))
            tip = np.tile([af.d, 0.0, af.h_motor], (n, 1))
            up = np.zeros((n, 3))
            up[:, 2] = THRUST_ARROW_M_PER_N * thrust[:, i]
            rec.send_columns(f"{arm}/thrust", indexes=times, columns=rr.Arrows3D.columns(
                origins=tip, vectors=up))

    def _log_state_series(self, series: np.ndarray) -> None:
        times, t = _times(series["t_us"]), series["t_us"].astype(np.int64)
        self._send_rows(f"plots/rotor_speed_rad_s/{self.name}", times, series["omega"])
        self._send_rows(f"plots/arm_angle_deg/{self.name}", times, np.degrees(series["sigma"]))
        if self._ref_t.size:
            # the set point in force at each state sample (the latest one not after it)
            k = np.searchsorted(self._ref_t, t, side="right") - 1
            ok = k >= 0
            if ok.any():
                error = series["pos"][ok] - self._ref_pos[k[ok]]
                self._send_rows(f"plots/position_error_m/{self.name}", _times(t[ok]), error)
            # keep the set points the next states may still need
            keep = self._ref_t >= t[-1] - 1_000_000
            keep[-1:] = True
            self._ref_t, self._ref_pos = self._ref_t[keep], self._ref_pos[keep]

    def _log_status(self, records: np.ndarray) -> None:
        status = np.stack([records["config"], records["mode"], records["sub_mode"]], axis=1)
        change = np.ones(len(status), dtype=bool)
        change[1:] = np.any(status[1:] != status[:-1], axis=1)
        if self._status is not None:
            change[0] = tuple(int(v) for v in status[0]) != self._status
        rows = np.flatnonzero(change)
        if rows.size == 0:
            return
        texts = [self._describe(*(int(v) for v in status[r])) for r in rows]
        self._status = tuple(int(v) for v in status[-1])  # type: ignore[assignment]
        times = _times(records["t_us"][rows])
        documents = rr.TextDocument.columns(text=[f"**{self.name}**: {x}" for x in texts],
                                            media_type=["text/markdown"] * len(texts))
        self.rec.send_columns(f"status/{self.name}", indexes=times, columns=documents)
        self.rec.send_columns(f"{self.root}/body/cog", indexes=times,
                              columns=rr.Points3D.columns(labels=[f"{self.name} {x}"
                                                                  for x in texts]))

    def _describe(self, config: int, mode: int, sub_mode: int) -> str:
        cfg = wire.CONFIG_BY_ID.get(config)
        arms = cfg.name if cfg is not None else "arms moving"
        return f"{arms}, {_mode_name(mode, sub_mode)}"


def _xyzw(r: np.ndarray) -> tuple[float, float, float, float]:
    w, x, y, z = quat_from_rot(r)
    return x, y, z, w


def _mode_name(main: int, sub: int) -> str:
    return _MODE_NAMES.get((main, sub)) or _MODE_NAMES.get((main, 0)) or f"mode {main}.{sub}"
