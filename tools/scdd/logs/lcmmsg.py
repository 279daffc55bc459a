"""The loop's LCM messages decoded from their fixed layout, without importing anything.

The state and command types of `scdd hil` (hil.msg_types) hold fixed-size arrays only, so a
message is a fixed number of big-endian bytes: the type's 8-byte fingerprint (the hash lcm-gen
computes from the member names, types and array sizes), then the members in order. The readers of
a log (`scdd log2csv`, `scdd diagnose` on a log) decode with this layout, computed from the robot's
description, instead of the lcm-gen Python classes: nothing a log's folder names is imported.
pytests/test_hil.py checks layout and fingerprint against the classes lcm-gen generates.

The same layout encodes: a controller of one's own (``scdd hil --controller external``, see
docs/loop.md) needs only this module and the ``lcm`` package::

    from scdd.logs import lcmmsg
    from scdd.model import description
    state, command = lcmmsg.codecs(description.load("my_robot.toml"))
    s = state.decode(data)                                  # bytes of SCDD_STATE -> Message
    lc.publish(lcmmsg.CHANNEL_COMMAND, command.encode(utime=s.utime, seq=n, tau=[...]))
"""
from __future__ import annotations

import struct

import numpy as np

_M64 = (1 << 64) - 1
# the loop's channels (scdd hil): the plant publishes a state on CHANNEL_STATE every tick and takes
# commands from CHANNEL_COMMAND; LCM_URL: the multicast group and port they use (ttl 0: never routed)
CHANNEL_STATE = "SCDD_STATE"
CHANNEL_COMMAND = "SCDD_COMMAND"
LCM_URL = "udpm://239.255.76.67:7667?ttl=0&recv_buf_size=8388608"
# LCM's primitive types: (numpy big-endian code, bytes)
_PRIMITIVE = {"int32_t": ">i4", "int64_t": ">i8", "double": ">f8"}


def state_members(n_a: int, n_chains: int):
    """(name, LCM type, array size or None) of a robot's state message, in hil.msg_types order."""
    return [("utime", "int64_t", None), ("seq", "int64_t", None), ("q_a", "double", n_a), ("qd_a", "double", n_a),
            ("tau_cmd", "double", n_a), ("cmd_seq", "int64_t", None), ("tip", "double", 3),
            ("arm_force", "double", n_chains), ("closure_error", "double", None), ("status", "int32_t", None),
            ("compute_us", "double", None)]


def command_members(n_a: int):
    """(name, LCM type, array size or None) of a robot's command message, in hil.msg_types order."""
    return [("utime", "int64_t", None), ("seq", "int64_t", None), ("tau", "double", n_a)]


def _signed(v):
    v &= _M64
    return v - (1 << 64) if v >> 63 else v


def _update(v, c):
    # lcmgen.c hash_update on int64_t: ((v << 8) ^ (v >> 55)) + c, the shift right arithmetic
    return _signed(((v << 8) ^ (v >> 55)) + c)


def _update_string(v, s):
    v = _update(v, len(s))
    for ch in s.encode("ascii"):
        v = _update(v, ch if ch < 128 else ch - 256)
    return v


def fingerprint(members) -> int:
    """The 64-bit fingerprint lcm-gen puts first in every encoded message of a struct without
    nested types (lcmgen.c lcm_struct_hash, then the rotation of _get_hash_recursive)."""
    v = 0x12345678
    for name, typ, size in members:
        v = _update_string(v, name)
        v = _update_string(v, typ)  # every member is primitive: its type is part of the hash
        if size is None:
            v = _update(v, 0)
        else:
            v = _update(v, 1)  # one dimension
            v = _update(v, 0)  # LCM_CONST: a fixed size
            v = _update_string(v, str(size))
    v &= _M64
    return ((v << 1) & _M64) + (v >> 63)


def dtype(members) -> np.dtype:
    """The packed big-endian record of an encoded message: the fingerprint, then the members."""
    return np.dtype([("_fingerprint", ">u8")]
                    + [(n, _PRIMITIVE[t]) if s is None else (n, _PRIMITIVE[t], (s,)) for n, t, s in members])


class Message:
    """One decoded message: its members as attributes (ints, floats, lists of floats), as the
    lcm-gen classes give them."""

    def __init__(self, **members):
        self.__dict__.update(members)

    def __repr__(self):
        return "Message(" + ", ".join(f"{k}={v!r}" for k, v in self.__dict__.items()) + ")"


class Decoder:
    """Decodes the encoded bytes of one message type: exactly its size and its fingerprint, or
    None (not a message of this type: another robot's, truncated, garbage); and encodes one."""

    def __init__(self, members):
        self.members = list(members)
        self.dtype = dtype(self.members)
        self.size = self.dtype.itemsize
        self.fingerprint = fingerprint(self.members)
        self._fp_bytes = struct.pack(">Q", self.fingerprint)

    def matches(self, data: bytes) -> bool:
        return len(data) == self.size and data[:8] == self._fp_bytes

    def decode(self, data: bytes):
        """One Message from its encoded bytes; ValueError (naming what is wrong) when they are not
        a message of this type."""
        data = bytes(data)
        if len(data) != self.size:
            raise ValueError(f"{len(data)} bytes, not the {self.size} of this message type")
        if data[:8] != self._fp_bytes:
            raise ValueError(f"fingerprint {data[:8].hex()}, not this message type's {self._fp_bytes.hex()}")
        return self.decode_many([data])[0][0]

    def encode(self, msg=None, **members) -> bytes:
        """The encoded bytes of a message: its members from ``msg`` (a Message, an lcm-gen object,
        a dict) and/or keywords. Every member must be given, arrays with exactly their size, values
        finite or not (the plant checks them); ValueError names a missing, unknown or mis-sized
        member."""
        vals = dict(msg) if isinstance(msg, dict) else ({n: getattr(msg, n) for n, _, _ in self.members
                                                          if hasattr(msg, n)} if msg is not None else {})
        vals.update(members)
        names = [n for n, _, _ in self.members]
        unknown = sorted(set(vals) - set(names))
        if unknown:
            raise ValueError(f"no member {', '.join(unknown)} in this message (members: {', '.join(names)})")
        missing = [n for n in names if n not in vals]
        if missing:
            raise ValueError(f"member {', '.join(missing)} not given (members: {', '.join(names)})")
        rec = np.zeros(1, dtype=self.dtype)
        rec["_fingerprint"] = self.fingerprint
        for n, t, size in self.members:
            v = vals[n]
            if size is not None:
                v = np.asarray(v, dtype=float if t == "double" else np.int64)
                if v.shape != (size,):
                    raise ValueError(f"member {n}: wants {size} values, got shape {v.shape}")
            elif t != "double" and (isinstance(v, float) or not np.issubdtype(np.asarray(v).dtype, np.integer)):
                raise ValueError(f"member {n}: wants an integer ({t}), got {type(v).__name__}")
            rec[n] = v
        return rec.tobytes()

    def decode_many(self, datas):
        """[Message] of the byte strings that match, in order, and the count of those that do not."""
        good = [d for d in datas if self.matches(d)]
        if not good:
            return [], len(datas)
        rec = np.frombuffer(b"".join(good), dtype=self.dtype)
        cols = {n: rec[n].tolist() for n, _, _ in self.members}  # Python ints and floats, never numpy scalars
        out = [Message(**{n: cols[n][k] for n, _, _ in self.members}) for k in range(len(good))]
        return out, len(datas) - len(good)


def decoders(desc):
    """(state Decoder, command Decoder) of a robot description (its sizes: actuated joints, chains)."""
    na, nch = len(desc.idx_a), len(desc.chains)
    return Decoder(state_members(na, nch)), Decoder(command_members(na))


def codecs(desc):
    """(state, command) of a robot description: each encodes (``encode(**members)`` -> bytes) and
    decodes (``decode(bytes)`` -> Message) its message type; the same objects as decoders()."""
    return decoders(desc)
