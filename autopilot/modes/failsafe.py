"""The failsafes: ground-station link loss (NAV_DLL_ACT), loss of the input a mode flies on
(Offboard setpoints: COM_OBL_RC_ACT) and a failed arm transition put the vehicle in Hold for
COM_FAIL_ACT_T, then Return or Land as configured; the cause clearing during the hold resumes
the mode that was flown. Timeouts are multiplied by the link time scale (the speed factor)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from autopilot.events import CRITICAL, NOTICE
from autopilot.modes import settings
from autopilot.modes.base import FlightMode, ModeKey
from autopilot.params import ParamTable
from autopilot.wire import (
    PX4_AUTO_LAND,
    PX4_AUTO_LOITER,
    PX4_AUTO_RTL,
    PX4_MAIN_AUTO,
)

HOLD, RETURN, LAND = ((PX4_MAIN_AUTO, PX4_AUTO_LOITER), (PX4_MAIN_AUTO, PX4_AUTO_RTL),
                      (PX4_MAIN_AUTO, PX4_AUTO_LAND))
_LINK_ACTIONS = {settings.DLL_HOLD: "hold", settings.DLL_RETURN: "return",
                 settings.DLL_LAND: "land"}
_INPUT_ACTIONS = {settings.OBL_RETURN: "return", settings.OBL_LAND: "land",
                  settings.OBL_HOLD: "hold"}


@dataclass
class Pending:
    kind: str  #: "link" | "input" | "fold"
    action: str  #: "hold" | "return" | "land"
    act_at_us: int  #: when the hold ends and the action starts
    resume: ModeKey  #: the mode to return to if the cause clears during the hold


class Failsafe:
    """``emit(t_us, value, text, severity)`` tells of a failsafe event; ``switch`` is the
    commander's mode switch."""

    def __init__(self, params: ParamTable, time_scale: Callable[[], float],
                 emit: Callable[[int, float, str, int], None],
                 switch: Callable[..., None]) -> None:
        self.p = params
        self.time_scale = time_scale
        self.emit = emit
        self.switch = switch
        self.pending: Pending | None = None  #: a failsafe holding before its action
        self.critical = False  #: a failsafe acted; cleared by the next mode change
        self.gcs_seen_us: int | None = None  #: last ground-station heartbeat

    def user_decision(self) -> None:
        """The operator took a decision: a pending failsafe and the critical flag end."""
        self.pending = None
        self.critical = False

    def check(self, t_us: int, mode: FlightMode, flying: bool) -> None:
        """One decision step: act when a hold ends, or trigger on a loss."""
        p, scale = self.p, self.time_scale()
        fs = self.pending
        if fs is not None:
            if t_us >= fs.act_at_us:
                self.pending = None
                self.critical = True
                self._act(t_us, fs)
            return
        if not flying:
            return
        if self.gcs_seen_us is not None and int(p["NAV_DLL_ACT"]) != settings.DLL_DISABLED:
            if (t_us - self.gcs_seen_us) * 1e-6 > p["COM_DL_LOSS_T"] * scale and \
                    mode.link_loss_failsafe:
                self.trigger(t_us, "link", _LINK_ACTIONS[int(p["NAV_DLL_ACT"])], mode.key,
                             "ground station link lost")
                return
        lost = mode.input_lost(t_us)
        if lost is not None:
            self.trigger(t_us, "input", _INPUT_ACTIONS[int(p["COM_OBL_RC_ACT"])], mode.key, lost)

    def trigger(self, t_us: int, kind: str, action: str, resume: ModeKey, why: str) -> None:
        hold_s = self.p["COM_FAIL_ACT_T"] * self.time_scale()
        self.pending = Pending(kind, action, t_us + int(hold_s * 1e6), resume)
        then = "" if action == "hold" else f", {action} in {self.p['COM_FAIL_ACT_T']:g} s"
        self.emit(t_us, 1.0, f"Failsafe: {why}, holding{then}", CRITICAL)
        self.switch(t_us, HOLD, quiet=True)

    def clear(self, t_us: int, kind: str, why: str) -> None:
        """The cause of a pending failsafe of ``kind`` is gone: back to the mode flown."""
        fs = self.pending
        if fs is None or fs.kind != kind:
            return
        self.pending = None
        self.emit(t_us, 0.0, f"Failsafe cleared: {why}", NOTICE)
        self.switch(t_us, fs.resume)

    def _act(self, t_us: int, fs: Pending) -> None:
        if fs.action == "return":
            self.emit(t_us, 2.0, "Failsafe: returning", CRITICAL)
            self.switch(t_us, RETURN, force_enter=True)
        elif fs.action == "land":
            self.emit(t_us, 3.0, "Failsafe: landing", CRITICAL)
            self.switch(t_us, LAND, force_enter=True)
        else:
            self.critical = True
