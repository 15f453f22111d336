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

Every recolour sends the geometry again with the colours (viser has no colour-only update),
and viser's event loop packs and zstd-compresses each GLB: its bytes are the cost of a
recolour. So indices are 16-bit where a mesh has fewer than 65,535 vertices, and a terrain
mesh (``quantize=True``) stores its positions as 16-bit integers (``KHR_mesh_quantization``,
which three.js reads): a node's translation and scale map them back, to within 1/131,070 of
the mesh's extent on each axis (4 mm on a 512 m tile). A tile of 16,384 vertices goes from
28 to 20 bytes a vertex.
"""

from __future__ import annotations

import json
import struct
from typing import Any

import numpy as np

__all__ = ["ColouredMesh", "srgb8_to_linear16", "rgba8_to_linear16"]

_LUT16 = np.round(
    np.where((c := np.arange(256) / 255.0) <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4) * 65535
).astype(np.uint16)
#: glTF component types and buffer-view targets.
_FLOAT, _USHORT, _UINT = 5126, 5123, 5125
_ARRAY, _ELEMENTS = 34962, 34963
#: Largest vertex count with 16-bit indices (65,535 is WebGL 2's primitive-restart index).
_MAX_USHORT_VERTICES = 65535
_QUANT = 65535


def srgb8_to_linear16(rgb: np.ndarray) -> np.ndarray:
    """sRGB uint8 values to linear uint16 (a 256-entry lookup table)."""
    return _LUT16[rgb]


def rgba8_to_linear16(rgba: np.ndarray) -> np.ndarray:
    """(N, 4) sRGB uint8 RGBA to (N, 4) linear uint16 RGBA (alpha scaled, not linearised)."""
    rgba = np.asarray(rgba, np.uint8)
    out = np.empty(rgba.shape, np.uint16)
    out[..., :3] = _LUT16[rgba[..., :3]]
    out[..., 3] = rgba[..., 3].astype(np.uint16) * 257
    return out


def _pad4(n: int) -> int:
    return (4 - n % 4) % 4


def _quantized_positions(pos: np.ndarray) -> tuple[np.ndarray, list[float], list[float]] | None:
    """(N, 4) uint16 positions (the fourth column padding to glTF's 4-byte stride), the node's
    translation and scale (not normalised integers: readers that ignore ``normalized``, such as
    trimesh, read them right too); None when a position is not finite."""
    if not len(pos) or not np.isfinite(pos).all():
        return None
    lo = pos.min(axis=0).astype(np.float64)
    extent = pos.max(axis=0).astype(np.float64) - lo
    extent[extent <= 0] = 1.0
    q = np.zeros((len(pos), 4), np.uint16)
    q[:, :3] = np.rint((pos - lo) * (_QUANT / extent))
    return q, lo.tolist(), (extent / _QUANT).tolist()


class ColouredMesh:
    """A triangle mesh whose colours change often and whose geometry does not.

    Parameters
    ----------
    vertices : (N, 3) float array
        Positions (float32, or 16-bit integers with ``quantize``).
    faces : (M, 3) int array
        Triangles; with ``strip`` a flat triangle-strip index list.
    opacity : float
        Material opacity; below 1 the material blends (``alphaMode: BLEND``).
    double_sided : bool
        Draw both faces.
    quantize : bool
        Store positions as 16-bit integers (``KHR_mesh_quantization``, see the module's notes);
        float32 where a position is not finite.
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, *, opacity: float = 1.0,
                 double_sided: bool = True, strip: bool = False, quantize: bool = False) -> None:
        pos = np.ascontiguousarray(vertices, dtype=np.float32).reshape(-1, 3)
        self.n_vertices = len(pos)
        index_dtype = np.uint16 if self.n_vertices <= _MAX_USHORT_VERTICES else np.uint32
        idx = np.ascontiguousarray(faces, dtype=index_dtype).reshape(-1)
        self._mode = 5 if strip else 4  # glTF TRIANGLE_STRIP or TRIANGLES
        self.n_indices = len(idx)
        self.n_faces = len(idx) - 2 if strip else len(idx) // 3
        self._opacity = float(opacity)
        self._double_sided = bool(double_sided)
        quantized = _quantized_positions(pos) if quantize else None
        if quantized is None:
            finite = pos[np.isfinite(pos).all(axis=1)]
            bounds = (finite.min(axis=0).tolist(), finite.max(axis=0).tolist()) if len(finite) else ([0.0] * 3,) * 2
            self._position: dict[str, Any] = {"componentType": _FLOAT, "min": bounds[0], "max": bounds[1]}
            self._node: dict[str, Any] = {"mesh": 0}
            pos_bytes = pos.tobytes()
        else:
            q, translation, scale = quantized
            self._position = {"componentType": _USHORT, "byteStride": 8,
                              "min": q[:, :3].min(axis=0).tolist(), "max": q[:, :3].max(axis=0).tolist()}
            self._node = {"mesh": 0, "translation": translation, "scale": scale}
            pos_bytes = q.tobytes()
        self.quantized = quantized is not None
        idx_bytes = idx.tobytes()
        self._index_type = _USHORT if index_dtype is np.uint16 else _UINT
        #: the geometry's bytes (positions, indices padded to 4) and their lengths
        self._geometry = pos_bytes + idx_bytes + b"\x00" * _pad4(len(idx_bytes))
        self._geometry_lens = (len(pos_bytes), len(idx_bytes))
        self._header_cache: dict[float, bytes] = {}

    def _document(self, opacity: float, extra: list[tuple[str, int, dict[str, Any]]],
                  png_len: int | None = None) -> tuple[dict[str, Any], int]:
        """The glTF JSON of the mesh with ``extra`` vertex attributes after the geometry:
        (attribute, byte length, accessor fields) each, then a PNG texture of ``png_len`` bytes
        if given; returns it and the BIN chunk's length."""
        pos_len, idx_len = self._geometry_lens
        views: list[dict[str, Any]] = []
        offset = 0

        def view(length: int, target: int | None, stride: int | None = None) -> int:
            nonlocal offset
            v: dict[str, Any] = {"buffer": 0, "byteOffset": offset, "byteLength": length}
            if target is not None:
                v["target"] = target
            if stride is not None:
                v["byteStride"] = stride
            views.append(v)
            offset += length + _pad4(length)
            return len(views) - 1

        position = dict(self._position)
        stride = position.pop("byteStride", None)
        accessors = [{"bufferView": view(pos_len, _ARRAY, stride), "count": self.n_vertices, "type": "VEC3",
                      **position},
                     {"bufferView": view(idx_len, _ELEMENTS), "componentType": self._index_type,
                      "count": self.n_indices, "type": "SCALAR"}]
        attributes = {"POSITION": 0}
        for name, length, fields in extra:
            attributes[name] = len(accessors)
            accessors.append({"bufferView": view(length, _ARRAY), "count": self.n_vertices, **fields})
        pbr: dict[str, Any] = {"baseColorFactor": [1.0, 1.0, 1.0, opacity], "metallicFactor": 0.0,
                               "roughnessFactor": 1.0}
        used = ["KHR_materials_unlit"] + (["KHR_mesh_quantization"] if self.quantized else [])
        doc: dict[str, Any] = {
            "asset": {"version": "2.0", "generator": "gisslip.viewer"},
            "extensionsUsed": used, "scene": 0, "scenes": [{"nodes": [0]}], "nodes": [self._node],
            "meshes": [{"primitives": [{"attributes": attributes, "indices": 1, "material": 0,
                                        "mode": self._mode}]}],
            "materials": [{"pbrMetallicRoughness": pbr, "doubleSided": self._double_sided,
                           "alphaMode": "BLEND" if opacity < 1.0 else "OPAQUE",
                           "extensions": {"KHR_materials_unlit": {}}}],
            "buffers": [{"byteLength": offset}], "bufferViews": views, "accessors": accessors,
        }
        if self.quantized:
            doc["extensionsRequired"] = ["KHR_mesh_quantization"]
        if png_len is not None:
            pbr["baseColorTexture"] = {"index": 0}
            doc.update({"textures": [{"sampler": 0, "source": 0}],
                        "images": [{"bufferView": view(png_len, None), "mimeType": "image/png"}],
                        "samplers": [{"magFilter": 9729, "minFilter": 9729, "wrapS": 33071, "wrapT": 33071}]})
            doc["buffers"][0]["byteLength"] = offset
        return doc, offset

    @staticmethod
    def _glb_header(doc: dict[str, Any], bin_len: int) -> bytes:
        js = json.dumps(doc, separators=(",", ":")).encode()
        js += b" " * _pad4(len(js))
        total = 12 + 8 + len(js) + 8 + bin_len
        return (struct.pack("<4sII", b"glTF", 2, total) + struct.pack("<I4s", len(js), b"JSON") + js
                + struct.pack("<I4s", bin_len, b"BIN\x00"))

    def _header(self, opacity: float) -> bytes:
        """GLB header + JSON chunk + BIN chunk header (depends only on sizes and the material)."""
        cached = self._header_cache.get(opacity)
        if cached is None:
            colour = ("COLOR_0", self.n_vertices * 8, {"componentType": _USHORT, "normalized": True, "type": "VEC4"})
            cached = self._header_cache[opacity] = self._glb_header(*self._document(opacity, [colour]))
        return cached

    def _colours(self, colors: np.ndarray) -> np.ndarray:
        col = np.ascontiguousarray(colors, dtype=np.uint16)
        if col.shape != (self.n_vertices, 4):
            raise ValueError(f"expected colours of shape ({self.n_vertices}, 4), got {col.shape}")
        return col

    def glb(self, colors: np.ndarray, opacity: float | None = None) -> bytearray:
        """The GLB for per-vertex ``colors``: (N, 4) uint16 linear RGBA (see :func:`srgb8_to_linear16`).

        A ``bytearray``, new each time: viser compares a new ``glb_data`` with the old one
        (hashing the old bytes, then comparing them, geometry first) before it sends it, some
        20 ms for a million vertices; a bytearray has no hash, so it is sent without that.
        """
        col = self._colours(colors)
        return bytearray().join([self._header(self._opacity if opacity is None else float(opacity)),
                                 self._geometry, col.data.cast("B")])

    def glb_textured(self, colors: np.ndarray, uv: np.ndarray, png: bytes, opacity: float | None = None) -> bytearray:
        """The GLB with a texture: ``png`` mapped by per-vertex ``uv`` ((N, 2), glTF's origin at
        the image's top left), multiplied by the vertex ``colors`` (the relief shade); linear
        filtering, no mipmaps, clamped at the edges."""
        col = self._colours(colors)
        tex = np.ascontiguousarray(uv, dtype=np.float32)
        if tex.shape != (self.n_vertices, 2):
            raise ValueError(f"expected uv of shape ({self.n_vertices}, 2), got {tex.shape}")
        n = self.n_vertices
        extra = [("COLOR_0", n * 8, {"componentType": _USHORT, "normalized": True, "type": "VEC4"}),
                 ("TEXCOORD_0", n * 8, {"componentType": _FLOAT, "type": "VEC2"})]
        doc, bin_len = self._document(self._opacity if opacity is None else float(opacity), extra, len(png))
        return bytearray().join([self._glb_header(doc, bin_len), self._geometry, col.data.cast("B"),
                                 tex.data.cast("B"), png, b"\x00" * _pad4(len(png))])
