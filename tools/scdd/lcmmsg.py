"""The loop's LCM messages decoded from their fixed layout, without importing anything.

The state and command types of `scdd hil` (hil.msg_types) hold fixed-size arrays only, so a
message is a fixed number of big-endian bytes: the type's 8-byte fingerprint (the hash lcm-gen
computes from the member names, types and array sizes), then the members in order. The readers of
a log (`scdd log2csv`, `scdd diagnose` on a log) decode with this layout, computed from the robot's
description, instead of the lcm-gen Python classes: nothing a log's folder names is imported.
pytests/test_hil.py checks layout and fingerprint against the classes lcm-gen generates.
"""
from __future__ import annotations

import struct

import numpy as np

_M64 = (1 << 64) - 1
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
    None (not a message of this type: another robot's, truncated, garbage)."""

    def __init__(self, members):
        self.members = list(members)
        self.dtype = dtype(self.members)
        self.size = self.dtype.itemsize
        self.fingerprint = fingerprint(self.members)
        self._fp_bytes = struct.pack(">Q", self.fingerprint)

    def matches(self, data: bytes) -> bool:
        return len(data) == self.size and data[:8] == self._fp_bytes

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
