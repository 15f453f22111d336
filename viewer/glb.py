"""A minimal binary glTF (GLB) writer for vertex-coloured triangle meshes, geometry cached.

viser 1.1's ``add_mesh_simple`` takes one colour per mesh; per-vertex colours travel as a
GLB (``add_glb``). Recolouring the terrain for a new slip limit changes only the colours,
so :class:`ColouredMesh` encodes positions and indices once and, for each new colouring,
joins the cached bytes with the new colour buffer: one memory copy, no re-encoding (trimesh's
exporter re-validates and re-packs the whole mesh each time, several times slower at 1M
vertices).

Colours are stored as linear RGBA, unsigned 16-bit normalised (glTF's ``COLOR_0`` is linear;
8 bits would band the dark end of an ortho image once linearised). The material is unlit
(``KHR_materials_unlit``): the viewer bakes its own relief shading into the colours, so what
the legend says is what the screen shows, in the map view and the 3D view alike.
"""

from __future__ import annotations

import json
import struct

import numpy as np

__all__ = ["ColouredMesh", "srgb8_to_linear16"]

_LUT16 = np.round(
    np.where((c := np.arange(256) / 255.0) <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4) * 65535
).astype(np.uint16)


def srgb8_to_linear16(rgb: np.ndarray) -> np.ndarray:
    """sRGB uint8 values to linear uint16 (a 256-entry lookup table)."""
    return _LUT16[rgb]


def _pad4(n: int) -> int:
    return (4 - n % 4) % 4


class ColouredMesh:
    """A triangle mesh whose colours change often and whose geometry does not.

    Parameters
    ----------
    vertices : (N, 3) float array
        Positions (converted to float32).
    faces : (M, 3) int array
        Triangles (uint32 indices); with ``strip`` a flat triangle-strip index list.
    opacity : float
        Material opacity; below 1 the material blends (``alphaMode: BLEND``).
    double_sided : bool
        Draw both faces.
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, *, opacity: float = 1.0,
                 double_sided: bool = True, strip: bool = False) -> None:
        pos = np.ascontiguousarray(vertices, dtype=np.float32).reshape(-1, 3)
        idx = np.ascontiguousarray(faces, dtype=np.uint32).reshape(-1)
        self.n_vertices = len(pos)
        self._mode = 5 if strip else 4  # glTF TRIANGLE_STRIP or TRIANGLES
        self.n_indices = len(idx)
        self.n_faces = len(idx) - 2 if strip else len(idx) // 3
        self._opacity = float(opacity)
        self._double_sided = bool(double_sided)
        finite = pos[np.isfinite(pos).all(axis=1)]
        self._min = finite.min(axis=0).tolist() if len(finite) else [0.0, 0.0, 0.0]
        self._max = finite.max(axis=0).tolist() if len(finite) else [0.0, 0.0, 0.0]
        self._pos_bytes = pos.tobytes()
        self._idx_bytes = idx.tobytes()
        self._header_cache: dict[float, bytes] = {}

    def _header(self, opacity: float) -> bytes:
        """GLB header + JSON chunk + BIN chunk header (depends only on sizes and the material)."""
        cached = self._header_cache.get(opacity)
        if cached is not None:
            return cached
        n, m3 = self.n_vertices, self.n_indices
        pos_len, idx_len, col_len = n * 12, m3 * 4, n * 8
        material = {
            "pbrMetallicRoughness": {"baseColorFactor": [1.0, 1.0, 1.0, opacity], "metallicFactor": 0.0,
                                     "roughnessFactor": 1.0},
            "doubleSided": self._double_sided,
            "alphaMode": "BLEND" if opacity < 1.0 else "OPAQUE",
            "extensions": {"KHR_materials_unlit": {}},
        }
        doc = {
            "asset": {"version": "2.0", "generator": "gisslip.viewer"},
            "extensionsUsed": ["KHR_materials_unlit"],
            "scene": 0,
            "scenes": [{"nodes": [0]}],
            "nodes": [{"mesh": 0}],
            "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "COLOR_0": 2}, "indices": 1,
                                        "material": 0, "mode": self._mode}]}],
            "materials": [material],
            "buffers": [{"byteLength": pos_len + idx_len + col_len}],
            "bufferViews": [
                {"buffer": 0, "byteOffset": 0, "byteLength": pos_len, "target": 34962},
                {"buffer": 0, "byteOffset": pos_len, "byteLength": idx_len, "target": 34963},
                {"buffer": 0, "byteOffset": pos_len + idx_len, "byteLength": col_len, "target": 34962},
            ],
            "accessors": [
                {"bufferView": 0, "componentType": 5126, "count": n, "type": "VEC3",
                 "min": self._min, "max": self._max},
                {"bufferView": 1, "componentType": 5125, "count": m3, "type": "SCALAR"},
                {"bufferView": 2, "componentType": 5123, "normalized": True, "count": n, "type": "VEC4"},
            ],
        }
        js = json.dumps(doc, separators=(",", ":")).encode()
        js += b" " * _pad4(len(js))
        bin_len = pos_len + idx_len + col_len  # all multiples of 4
        total = 12 + 8 + len(js) + 8 + bin_len
        head = (struct.pack("<4sII", b"glTF", 2, total) + struct.pack("<I4s", len(js), b"JSON") + js
                + struct.pack("<I4s", bin_len, b"BIN\x00"))
        self._header_cache[opacity] = head
        return head

    def glb(self, colors: np.ndarray, opacity: float | None = None) -> bytearray:
        """The GLB for per-vertex ``colors``: (N, 4) uint16 linear RGBA (see :func:`srgb8_to_linear16`).

        A ``bytearray``, new each time: viser compares a new ``glb_data`` with the old one
        (hashing the old bytes, then comparing them, geometry first) before it sends it, some
        20 ms for a million vertices; a bytearray has no hash, so it is sent without that.
        """
        col = np.ascontiguousarray(colors, dtype=np.uint16)
        if col.shape != (self.n_vertices, 4):
            raise ValueError(f"expected colours of shape ({self.n_vertices}, 4), got {col.shape}")
        return bytearray().join([self._header(self._opacity if opacity is None else float(opacity)),
                                 self._pos_bytes, self._idx_bytes, col.data.cast("B")])

    def glb_textured(self, colors: np.ndarray, uv: np.ndarray, png: bytes, opacity: float | None = None) -> bytearray:
        """The GLB with a texture: ``png`` mapped by per-vertex ``uv`` ((N, 2), glTF's origin at
        the image's top left), multiplied by the vertex ``colors`` (the relief shade); linear
        filtering, no mipmaps, clamped at the edges."""
        col = np.ascontiguousarray(colors, dtype=np.uint16)
        tex = np.ascontiguousarray(uv, dtype=np.float32)
        if col.shape != (self.n_vertices, 4) or tex.shape != (self.n_vertices, 2):
            raise ValueError(f"expected colours ({self.n_vertices}, 4) and uv ({self.n_vertices}, 2), "
                             f"got {col.shape} and {tex.shape}")
        n, m3 = self.n_vertices, self.n_indices
        lens = [n * 12, m3 * 4, n * 8, n * 8, len(png)]
        offsets = np.concatenate([[0], np.cumsum(lens)]).tolist()
        opacity = self._opacity if opacity is None else float(opacity)
        material = {
            "pbrMetallicRoughness": {"baseColorFactor": [1.0, 1.0, 1.0, opacity], "metallicFactor": 0.0,
                                     "roughnessFactor": 1.0, "baseColorTexture": {"index": 0}},
            "doubleSided": self._double_sided, "alphaMode": "BLEND" if opacity < 1.0 else "OPAQUE",
            "extensions": {"KHR_materials_unlit": {}},
        }
        views = [{"buffer": 0, "byteOffset": offsets[i], "byteLength": lens[i]} for i in range(5)]
        for i, target in ((0, 34962), (1, 34963), (2, 34962), (3, 34962)):
            views[i]["target"] = target
        doc = {
            "asset": {"version": "2.0", "generator": "gisslip.viewer"},
            "extensionsUsed": ["KHR_materials_unlit"], "scene": 0, "scenes": [{"nodes": [0]}],
            "nodes": [{"mesh": 0}],
            "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "COLOR_0": 2, "TEXCOORD_0": 3}, "indices": 1,
                                        "material": 0, "mode": self._mode}]}],
            "materials": [material], "textures": [{"sampler": 0, "source": 0}],
            "images": [{"bufferView": 4, "mimeType": "image/png"}],
            "samplers": [{"magFilter": 9729, "minFilter": 9729, "wrapS": 33071, "wrapT": 33071}],
            "buffers": [{"byteLength": offsets[5] + _pad4(len(png))}], "bufferViews": views,
            "accessors": [
                {"bufferView": 0, "componentType": 5126, "count": n, "type": "VEC3", "min": self._min,
                 "max": self._max},
                {"bufferView": 1, "componentType": 5125, "count": m3, "type": "SCALAR"},
                {"bufferView": 2, "componentType": 5123, "normalized": True, "count": n, "type": "VEC4"},
                {"bufferView": 3, "componentType": 5126, "count": n, "type": "VEC2"},
            ],
        }
        js = json.dumps(doc, separators=(",", ":")).encode()
        js += b" " * _pad4(len(js))
        bin_len = offsets[5] + _pad4(len(png))
        total = 12 + 8 + len(js) + 8 + bin_len
        head = (struct.pack("<4sII", b"glTF", 2, total) + struct.pack("<I4s", len(js), b"JSON") + js
                + struct.pack("<I4s", bin_len, b"BIN\x00"))
        return bytearray().join([head, self._pos_bytes, self._idx_bytes, col.data.cast("B"), tex.data.cast("B"), png,
                                 b"\x00" * _pad4(len(png))])


def rgba8_to_linear16(rgba: np.ndarray) -> np.ndarray:
    """(N, 4) sRGB uint8 RGBA to (N, 4) linear uint16 RGBA (alpha scaled, not linearised)."""
    rgba = np.asarray(rgba, np.uint8)
    out = np.empty(rgba.shape, np.uint16)
    out[..., :3] = _LUT16[rgba[..., :3]]
    out[..., 3] = rgba[..., 3].astype(np.uint16) * 257
    return out
