"""meshmark — robust blind watermarking of 3D triangle meshes in salient-point geodesic regions.

The main entry points, imported lazily (so that ``meshmark --help`` stays fast)::

    from meshmark import load_mesh, save_mesh, embed, extract, detect, Params, parse_hex
"""

from importlib import import_module

from meshmark.errors import MeshmarkError

__version__ = "0.1.0"

_LAZY = {
    "load_mesh": "meshmark.mesh", "save_mesh": "meshmark.mesh", "check_mesh": "meshmark.mesh",
    "Mesh": "meshmark.mesh", "Params": "meshmark.params", "parse_hex": "meshmark.payload",
    "parse_message": "meshmark.payload", "embed": "meshmark.watermark",
    "extract": "meshmark.watermark", "detect": "meshmark.watermark",
}

__all__ = ["MeshmarkError", "__version__", *_LAZY]


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'meshmark' has no attribute {name!r}")
