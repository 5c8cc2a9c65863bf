"""Payloads, keys and the detection statistic (the paper's eq. 15), independent of meshes.

* A payload is N bits (default 64), given as hex (N/4 digits) or as a short UTF-8 message (at most N/8
  bytes, zero-padded). Bit i of the payload is bit i of the big-endian number the hex spells.
* A secret key (any string) derives, through HMAC-SHA256, an XOR mask (scrambling) and a permutation of
  payload bits to histogram bins. With no key both are the identity: the paper's plain method. With a
  wrong key, extraction un-permutes and un-masks with the wrong schedule, so the recovered bits are
  independent of the payload — chance.
* Detection: per region, the correlation of eq. 15 between payload and extracted bits over the bins that
  were read (erasures left out). Under the null hypothesis (an unmarked mesh, or a wrong key) the extracted
  bits are independent fair coins; the tail probability of the correlation is computed *exactly* by
  enumerating the number of ones read among the payload's ones and among its zeros (two independent
  binomials). Without a key an unmarked mesh need not read fair coins, so the watermark module also
  takes the tail with the roles swapped (payload fair, reads given) and uses the larger. A region counts
  as detected when, Šidák-corrected for the number of regions read, the chance that any region of an
  unmarked mesh scores as high is at most ``false_positive_rate`` (default 1e-6).
"""

from __future__ import annotations

import hashlib
import hmac
import math
import re
from functools import lru_cache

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
    bits = np.asarray(bits, dtype=np.int64).ravel()
    pad = (-bits.size) % 4
    bits = np.concatenate([np.zeros(pad, np.int64), bits])
    return "".join(
        f"{int(''.join(map(str, bits[i:i + 4])), 2):x}" for i in range(0, bits.size, 4)
    )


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


def unscramble(bin_values, key: str | None, *, signed: bool = False) -> np.ndarray:
    """Bin values → payload order. Bits are un-masked; with ``signed`` the values are soft margins
    whose sign is flipped where the mask is 1."""
    bin_values = np.asarray(bin_values)
    mask, perm = key_schedule(key, bin_values.size)
    out = bin_values[perm]
    if signed:
        return np.where(mask == 1, -out, out)
    return (out ^ mask).astype(np.int8)


def check_bit_vectors(w, w_read, name: str) -> tuple[np.ndarray, np.ndarray]:
    """Two non-empty, equally long, finite vectors as float64 (one-line error naming ``name``)."""
    a = np.asarray(w, dtype=np.float64).reshape(-1)
    b = np.asarray(w_read, dtype=np.float64).reshape(-1)
    if a.size == 0 or a.shape != b.shape:
        raise MeshmarkError(
            f"{name} needs two non-empty bit vectors of equal length, got {a.size} and {b.size}"
        )
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise MeshmarkError(f"{name}: bit vectors contain NaN or infinite values")
    return a, b


def correlation(w, w_read) -> float:
    """Correlation between embedded and extracted bits (eq. 15), in [−1, 1].

    corr = Σ (w_n − w̄)(w'_n − w̄') / sqrt(Σ (w_n − w̄)² · Σ (w'_n − w̄')²)

    Zero variance: if either vector is constant, eq. 15 is 0/0 and the result is **0.0**, even when both
    are the same constant: a constant vector says nothing about which bits were embedded, so a detector
    must not reward it (an extractor that always read all ones would otherwise "detect" an all-ones
    payload), and 0 is what a random guess scores. :func:`null_tail` uses the same rule.
    """
    a, b = check_bit_vectors(w, w_read, "correlation")
    da, db = a - a.mean(), b - b.mean()
    saa, sbb = float(da @ da), float(db @ db)
    # relative tolerance: the floating-point residue of a constant vector is not variance
    if saa <= 1e-24 * max(1.0, float(np.abs(a).max())) ** 2 * a.size or \
            sbb <= 1e-24 * max(1.0, float(np.abs(b).max())) ** 2 * b.size:
        return 0.0
    return float(np.clip(float(da @ db) / np.sqrt(saa * sbb), -1.0, 1.0))


def _fair_binomial(n: int) -> np.ndarray:
    """P(k heads in n fair tosses), k = 0..n: exact integers divided once (correctly rounded even
    where the float binomial coefficient would overflow). scipy.stats is not imported for this:
    importing it took longer than a whole detection's reading (issue 9)."""
    return np.array([math.comb(n, k) / (1 << n) for k in range(n + 1)])


@lru_cache(maxsize=256)
def null_tail(n1: int, n0: int) -> tuple[np.ndarray, np.ndarray]:
    """Sorted attainable correlations and P(corr >= value) for random fair bits, payload with n1 ones
    and n0 zeros. Enumerates a ones read among the n1 and b among the n0 (independent binomials)."""
    a = np.arange(n1 + 1)[:, None]
    b = np.arange(n0 + 1)[None, :]
    n, m = n1 + n0, a + b
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = (n * a - n1 * m) / np.sqrt(float(n1) * n0 * m * (n - m))
    # The guard of `correlation`: a constant read vector (m = 0 or n) or a constant payload scores 0.
    corr = np.where((m == 0) | (m == n) | (n1 == 0) | (n0 == 0), 0.0, corr)
    prob = _fair_binomial(n1)[:, None] * _fair_binomial(n0)[None, :]
    corr, prob = np.round(corr.ravel(), 12), prob.ravel()
    order = np.argsort(corr)
    corr, prob = corr[order], prob[order]
    values, start = np.unique(corr, return_index=True)
    mass = np.add.reduceat(prob, start)
    tail = np.cumsum(mass[::-1])[::-1]
    return values, np.minimum(tail, 1.0)


def null_tail_probability(corr: float, n1: int, n0: int) -> float:
    """P(correlation >= corr) for independent fair bits against a payload with n1 ones, n0 zeros."""
    if n1 + n0 == 0:
        return 1.0
    values, tail = null_tail(int(n1), int(n0))
    i = np.searchsorted(values, round(float(corr), 12) - 1e-12, side="left")
    return float(tail[i]) if i < tail.size else 0.0


def familywise(p: float, n_regions: int) -> float:
    """Chance that at least one of ``n_regions`` independent regions reaches a level each has
    probability ``p`` of reaching (Šidák)."""
    n_regions = max(int(n_regions), 1)
    return float(-np.expm1(n_regions * np.log1p(-min(p, 1.0)))) if p < 1.0 else 1.0


def threshold(n1: int, n0: int, n_regions: int, false_positive_rate: float = 1e-6) -> float:
    """Smallest attainable correlation τ with familywise(P(corr >= τ), n_regions) <= rate.

    Returns ``inf`` when no correlation is rare enough (too few bits read).
    """
    values, tail = null_tail(int(n1), int(n0))
    ok = np.flatnonzero([familywise(p, n_regions) <= false_positive_rate for p in tail])
    return float(values[ok[0]]) if ok.size else float("inf")
