"""MAVLink 2 message signing (devguide "Message signing"), as PX4 does it since PR #26894.

A signed frame carries link id, a 48-bit timestamp (10 us units since 2015-01-01 GMT) and the
first 48 bits of SHA-256(key | header | payload | CRC | link id | timestamp). The vehicle has
one key; with it, every frame it sends is signed, and a signed frame that arrives is verified
against the stream (system, component, link id) it belongs to on the link it came by:

- a wrong signature is refused and changes nothing (pymavlink's ``check_signature`` stores the
  stream's timestamp before comparing the signature, so one forged frame with a huge timestamp
  would lock the real sender out; this module compares first);
- a timestamp not newer than the stream's last is refused (a replay);
- a new stream more than one minute behind the vehicle's timestamp is refused;
- otherwise the stream's timestamp, and the vehicle's (the larger of the two), move on.

Unsigned frames are refused while signing is required (``MAV_SIGN_CFG`` >= 1, the default: a
key means signing, as in PX4), except PX4's short list: HEARTBEAT, RADIO_STATUS, ADSB_VEHICLE,
COLLISION. SETUP_SIGNING must be signed with the current key whenever one is set.

The key and the timestamp persist as PX4 keeps them: a 40-byte file (32-byte key, then the
timestamp as uint64 little-endian), mode 0600.
"""

from __future__ import annotations

import hashlib
import os
import struct
import time
from collections.abc import Callable
from pathlib import Path

from autopilot.mavlink.dialect import mavlink

KEY_LEN = 32
#: The file PX4 keeps the key in (in its ``mavlink`` directory; here, the state directory).
KEY_FILE_NAME = "mavlink-signing-key.bin"
_FILE = struct.Struct(f"<{KEY_LEN}sQ")
#: 2015-01-01 00:00:00 GMT as a Unix time [s].
EPOCH_2015_S = 1420070400
#: A new stream may start at most this far behind the vehicle's timestamp [10 us] (1 min).
NEW_STREAM_WINDOW = 6_000_000
_SIG_LEN, _TRAILER_LEN = 6, 13
IFLAG_SIGNED = 0x01

#: Accepted unsigned even when signing is required (PX4's allowlist).
UNSIGNED_ALLOWED = frozenset((
    mavlink.MAVLINK_MSG_ID_HEARTBEAT, mavlink.MAVLINK_MSG_ID_RADIO_STATUS,
    mavlink.MAVLINK_MSG_ID_ADSB_VEHICLE, mavlink.MAVLINK_MSG_ID_COLLISION,
))

#: Why a frame was refused (the keys of ``LinkStats.refused``).
UNSIGNED, BAD_SIGNATURE, OLD_TIMESTAMP, STALE_STREAM = (
    "unsigned", "bad signature", "old timestamp", "stale new stream")


def timestamp_now(unix_s: float) -> int:
    """The signing timestamp of a Unix time: 10 us units since 2015-01-01."""
    return max(0, int((unix_s - EPOCH_2015_S) * 100_000))


def signature(key: bytes, signed_part: bytes) -> bytes:
    """The 6-byte signature of a frame's bytes up to and including link id and timestamp."""
    return hashlib.sha256(key + signed_part).digest()[:_SIG_LEN]


def trailer(key: bytes, frame: bytes, link_id: int, timestamp: int) -> bytes:
    """The 13 bytes that sign ``frame`` (header with the signed flag, payload, CRC)."""
    head = bytes((link_id,)) + timestamp.to_bytes(6, "little")
    return head + signature(key, frame + head)


def read_key_file(path: Path) -> tuple[bytes, int]:
    """(key, timestamp) of a PX4 key file; ValueError if it is not one."""
    data = path.read_bytes()
    if len(data) != _FILE.size:
        raise ValueError(f"{path}: {len(data)} bytes, a signing key file has {_FILE.size}")
    key, ts = _FILE.unpack(data)
    return key, ts


def parse_key(data: bytes, where: str) -> bytes:
    """A key given at start: 32 raw bytes, PX4's 40-byte file, or 64 hex digits."""
    text = data.strip()
    if len(data) in (KEY_LEN, _FILE.size):
        key = data[:KEY_LEN]
    elif len(text) == 2 * KEY_LEN:
        try:
            key = bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            raise ValueError(f"{where}: 64 characters but not hex digits") from None
    else:
        raise ValueError(f"{where}: not a signing key ({len(data)} bytes; give 32 raw bytes, "
                         f"PX4's {_FILE.size}-byte key file or 64 hex digits)")
    if not any(key):
        raise ValueError(f"{where}: an all-zero key means no signing")
    return key


class KeyStore:
    """The key file in a state directory."""

    def __init__(self, directory: Path) -> None:
        self.path = Path(directory) / KEY_FILE_NAME

    def load(self) -> tuple[bytes, int] | None:
        """The stored (key, timestamp); None if there is none or it is the zero key."""
        if not self.path.exists():
            return None
        key, ts = read_key_file(self.path)
        return (key, ts) if any(key) else None

    def save(self, key: bytes, timestamp: int) -> None:
        """Replace the file atomically, readable by its owner only."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}.tmp")
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "wb") as f:
            f.write(_FILE.pack(key, timestamp))
        os.replace(tmp, self.path)

    def remove(self) -> None:
        self.path.unlink(missing_ok=True)


class Signing:
    """The vehicle's signing state: its key (None: no signing), its timestamp, where it is
    kept, and whether unsigned frames are refused (``required``, read from the parameter)."""

    def __init__(self, required: Callable[[], bool],
                 clock: Callable[[], float] = time.time) -> None:
        self.required = required
        self.clock = clock
        self.store: KeyStore | None = None
        self.key: bytes | None = None
        self.timestamp = timestamp_now(clock())
        self._saved = 0
        #: called with the new key (None: signing off) when it changes
        self.on_change: Callable[[bytes | None], None] = lambda key: None

    def keep_in(self, store: KeyStore) -> None:
        """Keep the key in ``store`` from now on, and use the one it holds (ValueError if
        its file cannot be read or is not a key file)."""
        self.store = store
        try:
            stored = store.load()
        except OSError as exc:
            raise ValueError(f"cannot read {store.path}: {exc.strerror}") from None
        if stored is not None:
            key, ts = stored
            self._saved = ts
            self.timestamp = max(self.timestamp, ts)
            self.key = key
            self.on_change(key)

    def set_key(self, key: bytes | None, initial_timestamp: int = 0) -> None:
        """Use ``key`` from now on (None or all zeros: signing off) and keep it."""
        if key is not None and not any(key):
            key = None
        self.key = key
        self.timestamp = max(self.timestamp, initial_timestamp, timestamp_now(self.clock()))
        if self.store is not None:
            if key is None:
                self.store.remove()
            else:
                self.store.save(key, self.timestamp)
                self._saved = self.timestamp
        self.on_change(key)

    def next_timestamp(self) -> int:
        """The timestamp of the next frame sent: the clock, and strictly rising."""
        ts = timestamp_now(self.clock())
        self.timestamp = ts if ts > self.timestamp else self.timestamp + 1
        return self.timestamp

    def persist(self) -> None:
        """Write the timestamp to the key file if it moved (the spec: at least once a minute,
        and at shutdown)."""
        if self.key is not None and self.store is not None and self.timestamp != self._saved:
            self.store.save(self.key, self.timestamp)
            self._saved = self.timestamp


class LinkSigning:
    """Signing on one link: its link id, its incoming streams' timestamps, the verification
    of what arrives and the signing of what leaves."""

    def __init__(self, signing: Signing, link_id: int) -> None:
        self.signing = signing
        self.link_id = link_id & 0xFF
        self.streams: dict[tuple[int, int, int], int] = {}

    def check(self, frame: bytes, msg_id: int) -> str | None:
        """None if the (CRC-checked) frame is accepted, else why it is refused."""
        sg = self.signing
        key = sg.key
        if frame[0] != 0xFD or not frame[2] & IFLAG_SIGNED:
            if msg_id == mavlink.MAVLINK_MSG_ID_SETUP_SIGNING:
                return UNSIGNED  # with a key, only the key's holder may change it
            if msg_id in UNSIGNED_ALLOWED or not sg.required():
                return None
            return UNSIGNED
        if signature(key, frame[:-_SIG_LEN]) != frame[-_SIG_LEN:]:
            return BAD_SIGNATURE
        link_id = frame[-_TRAILER_LEN]
        ts = int.from_bytes(frame[-_TRAILER_LEN + 1 : -_SIG_LEN], "little")
        stream = (frame[5], frame[6], link_id)
        last = self.streams.get(stream)
        if last is None:
            if ts + NEW_STREAM_WINDOW < sg.timestamp:
                return STALE_STREAM
        elif ts <= last:
            return OLD_TIMESTAMP
        self.streams[stream] = ts
        if ts > sg.timestamp:
            sg.timestamp = ts
        return None

    def sign(self, frame: bytes) -> bytes:
        """``frame`` (built with the signed flag) with its signature block."""
        return frame + trailer(self.signing.key, frame, self.link_id,
                               self.signing.next_timestamp())


def setup_signing_refusal(msg, sysid: int, armed: bool, peer_is_local: bool,
                          has_key: bool) -> str | None:
    """Why a SETUP_SIGNING (already verified against the current key, if any) is refused;
    None to accept it. Without a key it is accepted only from this machine (loopback): it
    carries the key in clear."""
    if msg.target_system != sysid:
        return "SETUP_SIGNING refused: not for this system"
    if armed:
        return "SETUP_SIGNING refused: armed"
    if not has_key and not peer_is_local:
        return "SETUP_SIGNING refused: no key, not loopback"
    return None


def refusal_report(links) -> str:
    """One line: what signing refused so far on each link, by reason."""
    parts = []
    for link in links:
        if link.stats.refused:
            why = ", ".join(f"{r} {n}" for r, n in sorted(link.stats.refused.items()))
            parts.append(f"{link.name}: {why}")
    return "Signing refused " + "; ".join(parts)
