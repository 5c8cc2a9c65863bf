"""glTF constants, the GLB/JSON container (parsed and written) and helpers shared by the reader and
the writer: data: URIs, relative URIs, accessor values to and from float64, node transforms, strips
and fans to triangles. See :mod:`meshmark.io.gltf`.
"""

from __future__ import annotations

import base64
import json
import re
import struct
from urllib.parse import unquote_to_bytes

import numpy as np

from meshmark.io.core import _fail

_MAGIC = b"glTF"
_JSON_CHUNK = 0x4E4F534A
_BIN_CHUNK = 0x004E4942
_COMPONENT = {5120: "<i1", 5121: "<u1", 5122: "<i2", 5123: "<u2", 5125: "<u4", 5126: "<f4"}
_NCOMP = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_TRIANGLES, _STRIP, _FAN = 4, 5, 6
_OTHER_MODES = {0: "points", 1: "lines", 2: "line loop", 3: "line strip"}
_DRACO = "KHR_draco_mesh_compression"
_MESHOPT = ("EXT_meshopt_compression", "KHR_meshopt_compression")
_INSTANCING = "EXT_mesh_gpu_instancing"
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963
_SCHEME = re.compile(r"^[A-Za-z][A-Za-z0-9+.\-]+:")  # two letters at least: "C:" is a drive


# --- container and helpers -------------------------------------------------------------------------


def _is_index(i) -> bool:
    return isinstance(i, int) and not isinstance(i, bool) and i >= 0


def _obj(x) -> dict:
    return x if isinstance(x, dict) else {}


def _arr(x) -> list:
    return x if isinstance(x, list) else []


def _parse_container(path, data: bytes):
    """(container, JSON dict, BIN chunk or None, other chunks, pretty-printed?)."""
    if data[:4] == _MAGIC:
        if len(data) < 12:
            raise _fail(path, f"truncated GLB: {len(data)} bytes, the header alone is 12")
        version, length = struct.unpack_from("<II", data, 4)
        if version != 2:
            raise _fail(path, f"GLB version {version} is not supported (only glTF 2.0)")
        if length > len(data):
            raise _fail(path, f"truncated GLB: header says {length} bytes, file has {len(data)}")
        chunks, off = [], 12
        while off < length:
            if off + 8 > length:
                raise _fail(path, f"truncated GLB: chunk header at byte {off} is cut off")
            clen, ctype = struct.unpack_from("<II", data, off)
            if off + 8 + clen > length:
                raise _fail(path, f"truncated GLB: chunk {len(chunks)} needs {clen} bytes at byte "
                                  f"{off + 8}, the file ends at {length}")
            chunks.append((ctype, data[off + 8 : off + 8 + clen]))
            off += 8 + clen
        if not chunks or chunks[0][0] != _JSON_CHUNK:
            raise _fail(path, "malformed GLB: the first chunk is not the JSON chunk")
        text, container = chunks[0][1], "glb"
        binc = chunks[1][1] if len(chunks) > 1 and chunks[1][0] == _BIN_CHUNK else None
        extra = tuple(c for k, c in enumerate(chunks) if k and not (k == 1 and binc is not None))
    else:
        if data.lstrip()[:1] not in (b"{", b"\xef"):
            raise _fail(path, "not a glTF or GLB file (neither the 'glTF' magic nor a JSON object)")
        text, container, binc, extra = data, "gltf", None, ()
    try:
        doc = json.loads(text.decode("utf-8-sig"))
    except UnicodeDecodeError:
        raise _fail(path, "malformed glTF: the JSON is not UTF-8 text") from None
    except ValueError as exc:
        raise _fail(path, f"malformed glTF JSON ({exc})") from None
    if not isinstance(doc, dict):
        raise _fail(path, "not a glTF file (the JSON is not an object)")
    asset = doc.get("asset")
    version = asset.get("version") if isinstance(asset, dict) else None
    if not isinstance(version, str):
        raise _fail(path, "not a glTF file (no asset.version in the JSON)")
    if not version.startswith("2."):
        raise _fail(path, f"glTF version {version!r} is not supported (only 2.x)")
    pretty = b"\n" in text.strip()
    return container, doc, binc, extra, pretty


def _glb_bytes(doc: dict, binc: bytes | None, extra=()) -> bytes:
    j = json.dumps(doc, ensure_ascii=False, separators=(",", ":")).encode("utf-8")
    j += b" " * (-len(j) % 4)
    parts = [struct.pack("<II", len(j), _JSON_CHUNK), j]
    if binc is not None:
        b = bytes(binc) + b"\0" * (-len(binc) % 4)
        parts += [struct.pack("<II", len(b), _BIN_CHUNK), b]
    for ctype, c in extra:
        parts += [struct.pack("<II", len(c), ctype), c]
    body = b"".join(parts)
    return _MAGIC + struct.pack("<II", 2, 12 + len(body)) + body


def _json_bytes(doc: dict, pretty: bool) -> bytes:
    if pretty:
        return (json.dumps(doc, ensure_ascii=False, indent=2) + "\n").encode("utf-8")
    return json.dumps(doc, ensure_ascii=False, separators=(",", ":")).encode("utf-8")


def _data_uri(uri: str, path, what: str) -> bytes:
    head, sep, payload = uri.partition(",")
    if not sep:
        raise _fail(path, f"{what}: malformed data: URI (no comma)")
    if head.endswith(";base64"):
        try:
            return base64.b64decode(payload)
        except ValueError:
            raise _fail(path, f"{what}: malformed base64 in data: URI") from None
    return unquote_to_bytes(payload)


def _to_data_uri(data: bytes, old_uri=None) -> str:
    mime = "application/octet-stream"
    if isinstance(old_uri, str) and old_uri.startswith("data:"):
        mime = old_uri[5:].split(",", 1)[0].split(";", 1)[0] or mime
    return f"data:{mime};base64," + base64.b64encode(bytes(data)).decode("ascii")


def _is_relative(uri) -> bool:
    return isinstance(uri, str) and not uri.startswith("data:") and not _SCHEME.match(uri) \
        and not uri.startswith("/")


def _to_float(x: np.ndarray, dtype: np.dtype, normalized: bool) -> np.ndarray:
    """Stored values → float64 (dequantized for normalized integer types, as the spec says)."""
    y = x.astype(np.float64)
    if dtype.kind in "iu" and normalized:
        y = y / np.iinfo(dtype).max
        if dtype.kind == "i":
            y = np.maximum(y, -1.0)
    return y


def _from_float(y: np.ndarray, dtype: np.dtype, normalized: bool, clip: bool, path, what: str):
    """float64 → stored values (float32, or rounded integers; refused when not representable)."""
    if dtype.kind == "f":
        with np.errstate(over="ignore"):
            out = y.astype(dtype)
        if not np.all(np.isfinite(out)):
            raise _fail(path, f"{what}: new values overflow float32")
        return out
    info = np.iinfo(dtype)
    z = y * info.max if normalized else y
    z = np.round(z)
    lo = -info.max if (normalized and dtype.kind == "i") else info.min
    if clip:
        z = np.clip(z, lo, info.max)
    elif z.size and (z.min() < lo or z.max() > info.max):
        raise _fail(path, f"{what}: new values fall outside the range of the quantized accessor "
                          f"({dtype.name}{', normalized' if normalized else ''})")
    return z.astype(dtype)


def _local_matrix(node: dict, n: int, path) -> np.ndarray:
    try:
        if "matrix" in node:
            m = np.array(node["matrix"], dtype=np.float64)
            if m.shape != (16,):
                raise ValueError
            M = m.reshape(4, 4).T  # column-major
        else:
            t = np.array(node.get("translation", [0, 0, 0]), dtype=np.float64)
            q = np.array(node.get("rotation", [0, 0, 0, 1]), dtype=np.float64)
            s = np.array(node.get("scale", [1, 1, 1]), dtype=np.float64)
            if t.shape != (3,) or q.shape != (4,) or s.shape != (3,):
                raise ValueError
            nq = np.linalg.norm(q)
            if not nq > 0:
                raise ValueError
            x, y, z, w = q / nq
            R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                          [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                          [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
            M = np.eye(4)
            M[:3, :3] = R * s[None, :]
            M[:3, 3] = t
    except (TypeError, ValueError):
        raise _fail(path, f"node {n} has a malformed matrix/translation/rotation/scale") from None
    if not np.all(np.isfinite(M)):
        raise _fail(path, f"node {n} has a non-finite transform")
    return M


def _triangles(idx: np.ndarray, mode: int, path, where: str) -> np.ndarray:
    k = len(idx)
    if mode == _TRIANGLES:
        if k % 3:
            raise _fail(path, f"{where}: {k} indices is not a multiple of 3")
        return idx.reshape(-1, 3)
    if k < 3:
        return np.zeros((0, 3), np.int64)
    i = np.arange(k - 2)
    if mode == _STRIP:  # spec: {v_i, v_{i+(1+i%2)}, v_{i+(2-i%2)}}
        T = np.stack([idx[i], idx[i + 1 + i % 2], idx[i + 2 - i % 2]], axis=1)
    else:  # fan: {v_{i+1}, v_{i+2}, v_0}
        T = np.stack([idx[i + 1], idx[i + 2], np.full(k - 2, idx[0])], axis=1)
    keep = (T[:, 0] != T[:, 1]) & (T[:, 1] != T[:, 2]) & (T[:, 0] != T[:, 2])  # strip joins
    return T[keep]
