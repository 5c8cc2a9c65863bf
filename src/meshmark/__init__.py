"""meshmark — robust blind watermarking of 3D triangle meshes in salient-point geodesic regions."""

from meshmark.errors import MeshmarkError

__version__ = "0.1.0"

__all__ = ["MeshmarkError", "__version__"]
