"""Flood budgets of a MAVLink link: how much of the 1 ms loop whoever writes to it may use.

Decoding a frame costs ~20 us of Python and answering a request (a COMMAND_ACK and the
message built for it) several times that, so a few tens of datagrams per millisecond would
buy the whole loop. Each link therefore has two token buckets, refilled with simulation time
(per tick), which a frame must pass before it is decoded:

- ``input``: every frame looked at (heartbeats and setpoints too); once it is spent, whole
  datagrams are dropped unparsed;
- ``answers``: frames of the messages that make the vehicle answer (commands, parameter and
  mission requests, ping, timesync, FTP); the message id is read from the header, so a
  request over budget costs no decoding.

What is over budget is dropped and counted (``LinkStats.rx_over_budget``: frames, or whole
datagrams once the input budget is spent), never queued: a flood costs its reading. Bursts
up to the bucket size pass at once (a ground station asks for dozens of messages when it
connects); a sustained flood gets the refill rate, and what the vehicle answers it stays
bounded by the same rate. The host reports the drops (``MavlinkVehicle.rx_over_budget``).
"""

from __future__ import annotations

from dataclasses import dataclass

from autopilot.mavlink.dialect import COMMAND_CANCEL, mavlink

#: Frames looked at per link per tick at a sustained rate (1000/s: a ground station
#: streaming setpoints and sticks sends ~100/s), and the burst passed at once.
INPUT_PER_TICK, INPUT_BURST = 1.0, 256.0
#: Requests answered per link per tick at a sustained rate (250/s: an answer costs ~50 us,
#: so a flood of requests gets at most ~1 % of the loop), and the burst passed at once (a
#: ground station connecting asks for a few dozen things at once).
ANSWERS_PER_TICK, ANSWERS_BURST = 0.25, 64.0
TICK_US = 1000

#: The message ids whose handling sends an answer (ACK, value, item, reply).
REQUEST_IDS = frozenset({
    mavlink.MAVLINK_MSG_ID_COMMAND_LONG, mavlink.MAVLINK_MSG_ID_COMMAND_INT,
    COMMAND_CANCEL.msg_id, mavlink.MAVLINK_MSG_ID_SET_MODE,
    mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_LIST, mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_READ,
    mavlink.MAVLINK_MSG_ID_PARAM_SET, mavlink.MAVLINK_MSG_ID_MISSION_COUNT,
    mavlink.MAVLINK_MSG_ID_MISSION_ITEM_INT, mavlink.MAVLINK_MSG_ID_MISSION_ITEM,
    mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_LIST, mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_INT,
    mavlink.MAVLINK_MSG_ID_MISSION_REQUEST, mavlink.MAVLINK_MSG_ID_MISSION_CLEAR_ALL,
    mavlink.MAVLINK_MSG_ID_MISSION_SET_CURRENT, mavlink.MAVLINK_MSG_ID_MISSION_WRITE_PARTIAL_LIST,
    mavlink.MAVLINK_MSG_ID_PING, mavlink.MAVLINK_MSG_ID_TIMESYNC,
    mavlink.MAVLINK_MSG_ID_FILE_TRANSFER_PROTOCOL,
})


@dataclass
class Bucket:
    """A token bucket refilled by ``per_tick`` tokens per tick of simulation time, holding at
    most ``burst`` (it starts full)."""

    per_tick: float
    burst: float
    tokens: float = -1.0
    t_us: int = 0

    def __post_init__(self) -> None:
        if self.tokens < 0:
            self.tokens = self.burst

    def refill(self, t_us: int) -> None:
        if t_us > self.t_us:
            self.tokens = min(self.burst, self.tokens + self.per_tick * (t_us - self.t_us)
                              / TICK_US)
        self.t_us = t_us

    def take(self) -> bool:
        if self.tokens >= 1.0:
            self.tokens -= 1.0
            return True
        return False


class FloodBudget:
    """The two buckets of one link; ``admit(msg_id)`` says whether a frame may be decoded."""

    def __init__(self, input_per_tick: float = INPUT_PER_TICK, input_burst: float = INPUT_BURST,
                 answers_per_tick: float = ANSWERS_PER_TICK,
                 answers_burst: float = ANSWERS_BURST) -> None:
        self.input = Bucket(input_per_tick, input_burst)
        self.answers = Bucket(answers_per_tick, answers_burst)

    def refill(self, t_us: int) -> None:
        self.input.refill(t_us)
        self.answers.refill(t_us)

    def admit(self, msg_id: int) -> str:
        """'' if the frame may be decoded, else which budget it is over."""
        if not self.input.take():
            return "budget: input"
        if msg_id in REQUEST_IDS and not self.answers.take():
            return "budget: answers"
        return ""

    def spent(self, t_us: int) -> bool:
        """Whether the input budget is spent at ``t_us``: a datagram can be dropped whole,
        unread, which is all a flood may cost."""
        self.refill(t_us)
        return self.input.tokens < 1.0
