"""One MAVLink channel of the vehicle: its encoder (own sequence numbers, MAVLink 2 frames
from our system id and component 1), the transport it writes frames to, the parsing of what
arrives, the routing test, and the counters of what was dropped.

A datagram is parsed on its own: frames are found by their start marker and length, each is
checked (length, incompatibility flags, CRC with CRC_EXTRA) by pymavlink's decoder, and
anything that fails is dropped and counted. Garbage in one datagram can never swallow the
next, which a byte-stream parser carrying state across datagrams would allow.
"""

from __future__ import annotations

import inspect
import struct
from collections.abc import Callable
from dataclasses import dataclass, field
from operator import itemgetter

from autopilot.mavlink.budget import FloodBudget
from autopilot.mavlink.dialect import EXTRA_MESSAGES, decode_extra, mavlink
from autopilot.mavlink.signing import IFLAG_SIGNED, LinkSigning

try:  # the C CRC pymavlink uses when available
    from pymavlink.dialects.v20.development import mcrf4xx as _crc16
except ImportError:  # pragma: no cover - pymavlink without fastcrc
    _crc16 = None

MARKER_V1, MARKER_V2 = 0xFE, 0xFD
_HEADER_V1, _HEADER_V2, _CRC_LEN, _SIG_LEN = 6, 10, 2, 13
#: Largest datagram read at once (MAVLink frames are at most 280 bytes; batches fit in this).
MAX_DATAGRAM = 65536

GCS_PROFILE, API_PROFILE = "gcs", "api"
#: Outgoing frames are batched into datagrams of at most this many bytes (several MAVLink
#: frames per datagram is what routers do; every client parses them as a byte stream).
MAX_BATCH = 1400

#: A MAVLink 2 header: its first five bytes (marker, length, flags, seq) change from frame to
#: frame, the last five (system, component, message id) are the same for a link's message.
_HEAD = struct.Struct("<BBBBB")
_ADDRESS = struct.Struct("<BBHB")
_CRC = struct.Struct("<H")


class _Packer:
    """Fast MAVLink 2 payload packing of one generated pymavlink message class, from its
    constructor arguments: reordered to wire order and packed with the class's own struct.
    (pymavlink's generic pack spends most of its time in Python loops; this is the same
    bytes, checked by a test.)"""

    __slots__ = ("order", "arrays", "defaults", "struct", "msg_id", "crc_extra", "n")

    def __init__(self, cls: type) -> None:
        names = list(cls.fieldnames)
        wire = list(cls.ordered_fieldnames)
        self.order = itemgetter(*[names.index(n) for n in wire]) if len(wire) > 1 else (
            lambda args: (args[0],))
        # positions (in wire order) of numeric arrays, which the struct wants flattened
        self.arrays = tuple(i for i, n in enumerate(cls.lengths) if n > 1)
        params = list(inspect.signature(cls.__init__).parameters.values())[1:]
        self.defaults = tuple(p.default for p in params)
        self.n = len(names)
        self.struct = cls.unpacker
        self.msg_id = cls.id
        self.crc_extra = bytes((cls.crc_extra,))

    def payload(self, args: tuple) -> bytes:
        if len(args) < self.n:  # trailing (extension) fields left at their defaults
            args = args + self.defaults[len(args):]
        values = self.order(args)
        if self.arrays:
            flat: list = []
            for i, v in enumerate(values):
                if i in self.arrays:
                    flat.extend(v)
                else:
                    flat.append(v)
            values = flat
        return self.struct.pack(*values).rstrip(b"\0") or b"\0"


_PACKERS: dict[type, _Packer | None] = {}


def _packer_of(cls: type) -> _Packer | None:
    try:
        return _PACKERS[cls]
    except KeyError:
        ok = (_crc16 is not None and getattr(cls, "ordered_fieldnames", None)
              and mavlink.mavlink_map.get(getattr(cls, "id", -1)) is cls)
        p = _PACKERS[cls] = _Packer(cls) if ok else None
        return p


def _raw_name(msg: object, name: str) -> str:
    """The attribute holding a field's constructor value (char arrays keep their bytes as
    _<name>_raw; the public attribute is the decoded string)."""
    raw = f"_{name}_raw"
    return raw if hasattr(msg, raw) else name


class _Writer:
    """The file-like object pymavlink writes packed frames to (messages it packs itself)."""

    def __init__(self, link: Link) -> None:
        self._link = link

    def write(self, data: bytes) -> None:
        self._link._queue(bytes(data))


@dataclass
class ExtraDecoded:
    """A message of ``dialect.EXTRA_MESSAGES`` (pymavlink does not generate it)."""

    msg_id: int
    name: str
    fields: dict
    src_system: int
    src_component: int

    def get_type(self) -> str:
        return self.name

    def get_srcSystem(self) -> int:  # noqa: N802 - pymavlink's spelling
        return self.src_system

    def get_srcComponent(self) -> int:  # noqa: N802
        return self.src_component

    def __getattr__(self, name: str):
        try:
            return self.__dict__["fields"][name]
        except KeyError:
            raise AttributeError(name) from None


@dataclass
class LinkStats:
    rx_datagrams: int = 0
    rx_bytes: int = 0
    rx_messages: int = 0  #: decoded, valid frames
    rx_dropped: int = 0  #: bad frames: wrong CRC or length, truncated, bad flags, garbage
    rx_unknown: int = 0  #: well-formed frames of message ids this dialect does not know
    rx_ignored: int = 0  #: valid messages not addressed to us or not handled
    #: dropped undecoded by the flood budget: frames, or whole datagrams once it is spent
    rx_over_budget: int = 0
    by_reason: dict[str, int] = field(default_factory=dict)
    rx_refused: int = 0  #: valid frames refused by signing (``signing`` module)
    refused: dict[str, int] = field(default_factory=dict)  #: of them, by reason


class Link:
    """A MAVLink channel: encoder, transport and parser."""

    def __init__(
        self, name: str, profile: str, sysid: int, write: Callable[[bytes], None],
        compid: int = mavlink.MAV_COMP_ID_AUTOPILOT1,
    ) -> None:
        self.name = name
        self.profile = profile
        self.sysid, self.compid = sysid, compid
        self.write = write
        self.mav = mavlink.MAVLink(_Writer(self), srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True
        self.stats = LinkStats()
        self.budget = FloodBudget()
        self.tx_bytes = 0
        self.tx_messages = 0
        self.tx_datagrams = 0
        self.seq = 0
        self._out: list[bytes] = []
        self._out_len = 0
        #: the header's last five bytes of each message id sent (sysid and compid are fixed)
        self._addresses: dict[int, bytes] = {}
        #: called when the first frame of a batch is queued (the owner schedules a flush)
        self.on_pending: Callable[[], None] = lambda: None
        #: signing on this link while the vehicle has a key (None: frames go unsigned)
        self.signing: LinkSigning | None = None
        #: whether the datagram being handled came from this machine (the host sets it)
        self.peer_is_local = True

    # -- sending ----------------------------------------------------------------------------

    def send(self, msg: mavlink.MAVLink_message | tuple) -> None:
        """Queue one message, a pymavlink object or (class, constructor arguments); ``flush``
        writes the batch."""
        self.tx_messages += 1
        if type(msg) is tuple:
            cls, args = msg
        else:
            cls, args = type(msg), None
        p = _packer_of(cls)
        if p is None:
            if args is not None:
                msg = cls(*args)
            self.mav.seq = self.seq  # pymavlink packs it (messages it has no class for)
            if self.signing is None:
                self.mav.send(msg)
            else:
                self._send_signed_by_pymavlink(msg)
        else:
            if args is None:
                args = tuple(getattr(msg, _raw_name(msg, n)) for n in cls.fieldnames)
            payload = p.payload(args)
            address = self._addresses.get(p.msg_id)
            if address is None:
                address = self._addresses[p.msg_id] = _ADDRESS.pack(
                    self.sysid, self.compid, p.msg_id & 0xFFFF, p.msg_id >> 16)
            sg = self.signing
            body = _HEAD.pack(MARKER_V2, len(payload), 0 if sg is None else IFLAG_SIGNED, 0,
                              self.seq) + address + payload
            frame = body + _CRC.pack(_crc16(p.crc_extra, _crc16(body[1:], 0xFFFF)))
            self._queue(frame if sg is None else sg.sign(frame))
        self.seq = (self.seq + 1) & 0xFF

    def _send_signed_by_pymavlink(self, msg: mavlink.MAVLink_message) -> None:
        # its MAVLinkSigning signs correctly; the key is set only while it packs, so that its
        # decoder (which verifies differently from the spec) never checks what arrives
        sg, ps = self.signing, self.mav.signing
        ps.secret_key, ps.sign_outgoing = sg.signing.key, True
        ps.link_id, ps.timestamp = sg.link_id, sg.signing.next_timestamp()
        try:
            self.mav.send(msg)
        finally:
            ps.secret_key, ps.sign_outgoing = None, False

    def _queue(self, frame: bytes) -> None:
        if self._out_len + len(frame) > MAX_BATCH:
            self.flush()
        self._out.append(frame)
        self._out_len += len(frame)
        if len(self._out) == 1:
            self.on_pending()

    def flush(self) -> None:
        """Write the queued frames as one datagram."""
        if not self._out:
            return
        data = b"".join(self._out)
        self._out.clear()
        self._out_len = 0
        self.tx_bytes += len(data)
        self.tx_datagrams += 1
        self.write(data)

    # -- parsing ----------------------------------------------------------------------------

    def parse(self, data: bytes, t_us: int | None = None) -> list:
        """The valid messages in one datagram; bad frames are dropped and counted. With the
        simulation time ``t_us`` (the vehicle's loop), frames over the link's flood budget
        are dropped undecoded and counted too."""
        st = self.stats
        st.rx_datagrams += 1
        st.rx_bytes += len(data)
        budget = None
        if t_us is not None:
            budget = self.budget
            budget.refill(t_us)
        out = []
        n, i = len(data), 0
        failing = False  # count a run of consecutive failures once
        while i < n:
            b = data[i]
            if b != MARKER_V2 and b != MARKER_V1:
                j = _next_marker(data, i + 1)
                if not failing:
                    self._drop("garbage")
                    failing = True
                i = j
                continue
            frame_len = _frame_length(data, i)
            if frame_len <= 0 or i + frame_len > n:
                if not failing:
                    self._drop("truncated" if frame_len > 0 else "bad header")
                    failing = True
                i = _next_marker(data, i + 1)
                continue
            frame = data[i : i + frame_len]
            if budget is not None:
                over = budget.admit(_msg_id(frame))
                if over:
                    st.rx_over_budget += 1
                    st.by_reason[over] = st.by_reason.get(over, 0) + 1
                    failing = False
                    i += frame_len
                    continue
            msg = self._decode(frame)
            if msg is None:
                if not failing:
                    failing = True
                i = _next_marker(data, i + 1)
                continue
            if msg is _UNKNOWN:
                # an id we cannot check the CRC of: trust its length only if a frame (or the
                # end) follows, else it may be garbage hiding the next real frame
                end = i + frame_len
                if end == n or data[end] in (MARKER_V2, MARKER_V1):
                    self.stats.rx_unknown += 1
                    failing = False
                    i = end
                else:
                    if not failing:
                        self._drop("invalid")
                        failing = True
                    i = _next_marker(data, i + 1)
                continue
            failing = False
            i += frame_len
            if self.signing is not None:
                refusal = self.signing.check(frame, _msg_id(frame))
                if refusal is not None:
                    st.rx_refused += 1
                    st.refused[refusal] = st.refused.get(refusal, 0) + 1
                    continue
            st.rx_messages += 1
            out.append(msg)
        return out

    def over_budget(self, t_us: int, datagrams: int = 1) -> bool:
        """Whether the input budget is spent at ``t_us``; if so the ``datagrams`` at hand
        (the rest of what the host read in this tick: the budget refills only with the next
        one) are dropped unparsed and counted, which is all a flood may cost."""
        if not self.budget.spent(t_us):
            return False
        st = self.stats
        st.rx_datagrams += datagrams
        st.rx_over_budget += datagrams
        st.by_reason["budget: input"] = st.by_reason.get("budget: input", 0) + datagrams
        return True

    def _decode(self, frame: bytes):
        try:
            msg = self.mav.decode(bytearray(frame))
        except mavlink.MAVError as exc:
            text = str(getattr(exc, "message", exc))
            self._drop("crc" if "CRC" in text else "invalid")
            return None
        except Exception:  # noqa: BLE001 - hostile bytes must never reach the loop
            self._drop("invalid")
            return None
        if isinstance(msg, mavlink.MAVLink_unknown):
            decoded = decode_extra(frame)
            if decoded is not None:
                definition, fields = decoded
                return ExtraDecoded(definition.msg_id, definition.name, fields,
                                    frame[5], frame[6])
            if _msg_id(frame) in EXTRA_MESSAGES:
                self._drop("crc")
                return None
            return _UNKNOWN
        return msg

    def _drop(self, reason: str) -> None:
        st = self.stats
        st.rx_dropped += 1
        st.by_reason[reason] = st.by_reason.get(reason, 0) + 1


_UNKNOWN = object()


def _msg_id(frame: bytes) -> int:
    return frame[7] | (frame[8] << 8) | (frame[9] << 16) if frame[0] == MARKER_V2 else frame[5]


def _next_marker(data: bytes, start: int) -> int:
    a, b = data.find(b"\xfd", start), data.find(b"\xfe", start)
    if a < 0:
        return b if b >= 0 else len(data)
    return a if b < 0 else min(a, b)


def _frame_length(data: bytes, i: int) -> int:
    """Length of the frame starting at ``i`` from its header; 0 if the header is incomplete,
    -1 if it is impossible."""
    n = len(data) - i
    if data[i] == MARKER_V2:
        if n < 3:
            return 0
        flags = data[i + 2]
        if flags & ~IFLAG_SIGNED:
            return -1
        return _HEADER_V2 + data[i + 1] + _CRC_LEN + (_SIG_LEN if flags & IFLAG_SIGNED else 0)
    if n < 2:
        return 0
    return _HEADER_V1 + data[i + 1] + _CRC_LEN


def addressed_to_us(target_system: int, target_component: int | None, sysid: int,
                    compid: int = mavlink.MAV_COMP_ID_AUTOPILOT1) -> bool:
    """Routing (devguide): process if the target system is 0 (broadcast) or ours and the
    target component is 0 or ours."""
    if target_system not in (0, sysid):
        return False
    return target_component is None or target_component in (0, compid)
