"""Payloads and keys, independent of meshes.

* A payload is N bits (default 64), given as hex (N/4 digits) or as a short UTF-8 message (at most N/8
  bytes, zero-padded). Bit i of the payload is bit i of the big-endian number the hex spells.
* A secret key (any string) derives, through HMAC-SHA256, an XOR mask (scrambling) and a permutation of
  payload bits to histogram bins. With no key both are the identity: the paper's plain method. With a
  wrong key, extraction un-permutes and un-masks with the wrong schedule, so the recovered bits are
  independent of the payload — chance.

The detection statistic (eq. 15) and its exact null are :mod:`meshmark.statistics`.
"""

from __future__ import annotations

import hashlib
import hmac
import re

import numpy as np

from meshmark.errors import MeshmarkError

_HEX = re.compile(r"^(0x)?[0-9a-fA-F]+$")


def parse_hex(text: str, n_bits: int = 64) -> np.ndarray:
    """Payload bits from a hex string of exactly ``n_bits / 4`` digits (optional ``0x``)."""
    if n_bits <= 0 or n_bits % 4:
        raise MeshmarkError(f"a hex payload needs a bit count that is a multiple of 4, not {n_bits}")
    text = text.strip().replace("_", "")
    if not _HEX.match(text):
        raise MeshmarkError(f"payload {text!r} is not hexadecimal")
    digits = text[2:] if text.lower().startswith("0x") else text
    if len(digits) != n_bits // 4:
        raise MeshmarkError(
            f"payload has {len(digits)} hex digits; {n_bits} bits need exactly {n_bits // 4}"
        )
    value = int(digits, 16)
    return np.array([(value >> (n_bits - 1 - i)) & 1 for i in range(n_bits)], dtype=np.int8)


def parse_message(text: str, n_bits: int = 64) -> np.ndarray:
    """Payload bits from a UTF-8 message of at most ``n_bits / 8`` bytes, zero-padded on the right."""
    if n_bits <= 0 or n_bits % 8:
        raise MeshmarkError(f"a text message needs a bit count that is a multiple of 8, not {n_bits}")
    data = text.encode("utf-8")
    if len(data) > n_bits // 8:
        raise MeshmarkError(
            f"message is {len(data)} bytes in UTF-8; {n_bits} bits hold at most {n_bits // 8}"
        )
    data = data.ljust(n_bits // 8, b"\0")
    return np.unpackbits(np.frombuffer(data, dtype=np.uint8)).astype(np.int8)


def to_hex(bits) -> str:
    """Hex string of a bit array (length rounded up to whole digits, leading bits first)."""
    bits = np.asarray(bits).ravel().astype(np.uint8)
    digits = (bits.size + 3) // 4
    # left-pad to whole bytes, pack, and keep the last `digits` hex digits (a padded byte's first
    # digit is 0 when the length is not a multiple of 8)
    packed = np.packbits(np.concatenate([np.zeros((-bits.size) % 8, np.uint8), bits]))
    return packed.tobytes().hex()[len(packed) * 2 - digits:] if digits else ""


def to_message(bits) -> str:
    """Decode bits as a zero-padded UTF-8 message (undecodable bytes replaced)."""
    data = np.packbits(np.asarray(bits, dtype=np.uint8)).tobytes().rstrip(b"\0")
    return data.decode("utf-8", errors="replace")


def key_schedule(key: str | None, n_bits: int) -> tuple[np.ndarray, np.ndarray]:
    """XOR mask and bit→bin permutation derived from a secret key by HMAC-SHA256.

    Returns ``(mask, perm)``: payload bit ``i`` goes, XOR ``mask[i]``, into bin ``perm[i]``.
    ``key=None`` gives the identity (no mask, bit i in bin i).
    """
    if key is None:
        return np.zeros(n_bits, np.int8), np.arange(n_bits)
    digest = hmac.new(key.encode("utf-8"), f"meshmark/v1/{n_bits}".encode(), hashlib.sha256)
    rng = np.random.Generator(np.random.PCG64(int.from_bytes(digest.digest(), "big")))
    mask = rng.integers(0, 2, n_bits).astype(np.int8)
    perm = rng.permutation(n_bits)
    return mask, perm


def key_fingerprint(key: str | None) -> str:
    """A public name for a key: the first 16 hex digits of HMAC-SHA256(key, "meshmark/fingerprint").

    It tells two keys apart in a report without revealing either (it is a different HMAC message
    from :func:`key_schedule`'s, so it says nothing about the mask or permutation). ``None``: "none".
    """
    if key is None:
        return "none"
    return hmac.new(key.encode("utf-8"), b"meshmark/fingerprint", hashlib.sha256).hexdigest()[:16]


def scramble(bits, key: str | None) -> np.ndarray:
    """Payload bits → bin bits (what is embedded) under ``key``."""
    bits = np.asarray(bits, dtype=np.int8)
    mask, perm = key_schedule(key, bits.size)
    out = np.empty_like(bits)
    out[perm] = bits ^ mask
    return out


def unscramble(bin_values, key: str | None, *, signed: bool = False,
               schedule: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """Bin values → payload order (the last axis: one reading, or a stack of them). Bits are
    un-masked; with ``signed`` the values are soft margins whose sign is flipped where the mask is
    1. ``schedule``: ``key_schedule(key, n_bits)`` if the caller has it (HMAC and a generator per
    call cost more than the rest when many readings are undone under one key)."""
    bin_values = np.asarray(bin_values)
    mask, perm = key_schedule(key, bin_values.shape[-1]) if schedule is None else schedule
    out = bin_values[..., perm]
    if signed:
        return np.where(mask == 1, -out, out)
    return (out ^ mask).astype(np.int8)
