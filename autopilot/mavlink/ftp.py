"""MAVLink FTP, answered with NAKs: the vehicle has no file system to offer.

The capability bit stays clear, so QGroundControl never asks; MAVProxy tries FTP for its
parameter download whatever the bit says, and falls back to the PARAM protocol as soon as it
gets a NAK (instead of after its timeouts).
"""

from __future__ import annotations

import struct

#: Payload header: seq_number, session, opcode, size, req_opcode, burst_complete, padding,
#: offset (then data).
_HEADER = struct.Struct("<HBBBBBBI")
OP_NAK = 129
ERR_UNKNOWN_COMMAND, ERR_FILE_NOT_FOUND = 7, 10
#: Requests naming a path: the answer is "no such file".
_PATH_OPCODES = {3, 4, 6, 7, 8, 9, 10, 11, 13, 14, 15}
PAYLOAD_LEN = 251


def nak(request: bytes | list[int]) -> list[int]:
    """The NAK payload answering an FTP request payload."""
    raw = bytes(request[: _HEADER.size]).ljust(_HEADER.size, b"\0")
    seq, session, opcode, _size, _req, _burst, _pad, _offset = _HEADER.unpack(raw)
    error = ERR_FILE_NOT_FOUND if opcode in _PATH_OPCODES else ERR_UNKNOWN_COMMAND
    reply = _HEADER.pack((seq + 1) & 0xFFFF, session, OP_NAK, 1, opcode, 0, 0, 0) + bytes([error])
    return list(reply.ljust(PAYLOAD_LEN, b"\0"))
