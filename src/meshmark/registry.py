"""A registry of issued marks: which payload went to which recipient, for which asset (issue 10).

An asset owner hands each customer a differently marked copy; when a copy turns up, the payload
read from it names the customer (:mod:`meshmark.trace`). The registry is one SQLite file (stdlib
``sqlite3``; nothing to install or run), safe for several processes marking at once:

* a payload is *reserved* — drawn at random, at least ``min_distance`` bits (Hamming) from every
  payload already issued for the same asset under the same key, and inserted as ``pending`` — in
  one ``BEGIN IMMEDIATE`` transaction, so two workers cannot draw conflicting payloads;
* the copy is then marked and written, and the row *confirmed* with the output's SHA-256; a failed
  embedding *cancels* (deletes) its reservation. Only confirmed rows are traced.

Distance: random 64-bit payloads are 32 ± 4 bits apart; the default minimum, a quarter of the bits,
keeps any two issued payloads' correlation at most ½ — under the detection thresholds (τ 0.60 for
the global carrier, ≈ 0.69 for a local one), so a copy marked for one recipient never reads as
another's. The key itself is never stored, only its
fingerprint (:func:`meshmark.payload.key_fingerprint`).
"""

from __future__ import annotations

import json
import secrets
import sqlite3
from dataclasses import asdict, dataclass
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from meshmark.errors import MeshmarkError
from meshmark.params import Params
from meshmark.payload import key_fingerprint, parse_hex, to_hex

SCHEMA_VERSION = 1
ALL_KEYS = object()   # Registry.issued(key=...) default: marks under any key
_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (name TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS marks (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    asset TEXT NOT NULL,
    recipient TEXT NOT NULL,
    payload TEXT NOT NULL,
    n_bits INTEGER NOT NULL,
    key_fingerprint TEXT NOT NULL,
    method TEXT NOT NULL,
    params TEXT NOT NULL,
    input_sha256 TEXT NOT NULL,
    output_name TEXT,
    output_sha256 TEXT,
    status TEXT NOT NULL CHECK (status IN ('pending', 'issued')),
    created TEXT NOT NULL,
    UNIQUE (asset, key_fingerprint, payload)
);
CREATE INDEX IF NOT EXISTS marks_by_key ON marks (key_fingerprint, asset);
"""


@dataclass(frozen=True)
class Issued:
    """One row of the registry: a payload issued (or reserved) for a recipient's copy of an asset."""

    id: int
    asset: str
    recipient: str
    payload: str              # hex
    n_bits: int
    key_fingerprint: str
    method: str
    params: dict
    input_sha256: str
    output_name: str | None
    output_sha256: str | None
    status: str
    created: str

    def to_dict(self) -> dict:
        return asdict(self)


def _row(r: sqlite3.Row) -> Issued:
    d = dict(r)
    d["params"] = json.loads(d["params"])
    return Issued(**d)


def hamming(a: str, b: str) -> int:
    """Bits in which two hex payloads differ."""
    return bin(int(a, 16) ^ int(b, 16)).count("1")


class Registry:
    """The registry in the SQLite file ``path`` (created with its schema when missing).

    Use as a context manager, or call :meth:`close`.
    """

    def __init__(self, path, *, create: bool = True, timeout: float = 60.0):
        self.path = Path(path)
        if self.path.is_dir():
            raise MeshmarkError(f"{self.path}: registry is a directory")
        if not create and not self.path.is_file():
            raise MeshmarkError(f"{self.path}: no such registry")
        if not self.path.parent.is_dir():
            raise MeshmarkError(f"{self.path}: directory {self.path.parent} does not exist")
        try:
            if create:
                self._db = sqlite3.connect(self.path, timeout=timeout, isolation_level=None)
            else:  # read only: never turn someone's file into a database
                self._db = sqlite3.connect(f"{self.path.resolve().as_uri()}?mode=ro", uri=True,
                                           timeout=timeout, isolation_level=None)
            self._db.row_factory = sqlite3.Row
            tables = {r[0] for r in self._db.execute("SELECT name FROM sqlite_master")}
            if not create and not {"meta", "marks"} <= tables:
                raise MeshmarkError(f"{self.path}: not a meshmark registry")
            if create:
                # the default rollback journal, not WAL: a reader leaves no -wal/-shm files beside
                # the registry, and BEGIN IMMEDIATE serialises writers either way
                self._db.executescript(_SCHEMA)
            version = self._db.execute("SELECT value FROM meta WHERE name='schema'").fetchone()
            if version is None and create:
                self._db.execute("INSERT OR IGNORE INTO meta VALUES ('schema', ?)", (str(SCHEMA_VERSION),))
            elif version is None or int(version[0]) != SCHEMA_VERSION:
                raise MeshmarkError(f"{self.path}: registry schema {version and version[0]}, this "
                                    f"meshmark reads {SCHEMA_VERSION}")
        except sqlite3.DatabaseError as exc:
            raise MeshmarkError(f"{self.path}: not a meshmark registry ({exc})") from None

    def close(self) -> None:
        self._db.close()

    def __enter__(self) -> Registry:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # --- issuing ---------------------------------------------------------------------------

    def reserve(self, *, asset: str, recipient: str, key: str | None, params: Params,
                input_sha256: str, min_distance: int | None = None,
                rng: np.random.Generator | None = None, tries: int = 10_000) -> Issued:
        """Draw a fresh payload for ``recipient``'s copy of ``asset`` and record it as pending.

        The payload is uniformly random among those at least ``min_distance`` bits (default a
        quarter of ``params.n_bits``) from every payload issued or reserved for this asset and key.
        """
        if not asset or not recipient:
            raise MeshmarkError("asset and recipient names must not be empty")
        n = params.n_bits
        d_min = n // 4 if min_distance is None else int(min_distance)
        fp = key_fingerprint(key)
        draw = (lambda: secrets.randbits(n)) if rng is None else (
            lambda: int.from_bytes(rng.bytes((n + 7) // 8), "big") >> (-n % 8))
        with self._transaction():
            taken = [r[0] for r in self._db.execute(
                "SELECT payload FROM marks WHERE asset=? AND key_fingerprint=? AND n_bits=?",
                (asset, fp, n))]
            for _ in range(tries):
                value = draw()
                if value in (0, (1 << n) - 1):
                    continue      # a payload needs both 0s and 1s (its correlation is undefined)
                payload = to_hex(parse_hex(f"{value:0{(n + 3) // 4}x}", n))
                if all(hamming(payload, t) >= d_min for t in taken):
                    break
            else:
                raise MeshmarkError(
                    f"no payload at least {d_min} bits from the {len(taken)} issued for {asset!r}: "
                    "use more bits (--bits) or a smaller minimum distance")
            cur = self._db.execute(
                "INSERT INTO marks (asset, recipient, payload, n_bits, key_fingerprint, method, "
                "params, input_sha256, status, created) VALUES (?,?,?,?,?,?,?,?, 'pending', ?)",
                (asset, recipient, payload, n, fp, params.method,
                 json.dumps(asdict(params), default=str), input_sha256, _now()))
            return self.get(cur.lastrowid)

    def confirm(self, mark_id: int, *, output_name: str, output_sha256: str) -> Issued:
        """The copy carrying reservation ``mark_id`` was written: record it as issued."""
        with self._transaction():
            self._db.execute("UPDATE marks SET status='issued', output_name=?, output_sha256=? "
                             "WHERE id=?", (output_name, output_sha256, mark_id))
        return self.get(mark_id)

    def cancel(self, mark_id: int) -> None:
        """Forget a reservation whose copy was not written."""
        with self._transaction():
            self._db.execute("DELETE FROM marks WHERE id=? AND status='pending'", (mark_id,))

    # --- reading ---------------------------------------------------------------------------

    def get(self, mark_id: int) -> Issued:
        r = self._db.execute("SELECT * FROM marks WHERE id=?", (int(mark_id),)).fetchone()
        if r is None:
            raise MeshmarkError(f"{self.path}: no mark with id {mark_id}")
        return _row(r)

    def issued(self, *, key=ALL_KEYS, asset: str | None = None,
               include_pending: bool = False) -> list[Issued]:
        """The marks recorded, oldest first; ``key`` (a str or None): only those issued under it."""
        sql, args = "SELECT * FROM marks WHERE 1=1", []
        if key is not ALL_KEYS:
            sql += " AND key_fingerprint=?"
            args.append(key_fingerprint(key))
        if asset is not None:
            sql += " AND asset=?"
            args.append(asset)
        if not include_pending:
            sql += " AND status='issued'"
        return [_row(r) for r in self._db.execute(sql + " ORDER BY id", args)]

    def _transaction(self):
        db = self._db

        class _Tx:
            def __enter__(self):
                db.execute("BEGIN IMMEDIATE")

            def __exit__(self, kind, *_):
                db.execute("COMMIT" if kind is None else "ROLLBACK")

        return _Tx()


def _now() -> str:
    return datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
