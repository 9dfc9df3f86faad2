"""Minimal glTF 2.0 binary (GLB) assembly: a growing binary buffer with accessors, and the GLB container."""

from __future__ import annotations

import json
import struct

import numpy as np

GLB_MAGIC = b"glTF"
GLB_VERSION = 2
CHUNK_JSON = 0x4E4F534A  # "JSON"
CHUNK_BIN = 0x004E4942  # "BIN\0"
COMPONENT_TYPES = {np.dtype(np.float32): 5126, np.dtype(np.uint32): 5125, np.dtype(np.uint16): 5123,
                   np.dtype(np.uint8): 5121}
ACCESSOR_TYPES = {1: "SCALAR", 2: "VEC2", 3: "VEC3", 4: "VEC4", 16: "MAT4"}
TARGET_ARRAY = 34962
TARGET_ELEMENTS = 34963


class GltfBuffer:
    """Accumulates typed arrays into one binary buffer and the `bufferViews` / `accessors` that describe them."""

    def __init__(self):
        self.chunks: list[bytes] = []
        self.size = 0
        self.buffer_views: list[dict] = []
        self.accessors: list[dict] = []

    def add(self, array: np.ndarray, *, target: int | None = None, with_bounds: bool = False,
            accessor_type: str | None = None) -> int:
        """Append `array (count, components)` (or `(count,)`) and return its accessor index."""
        array = np.ascontiguousarray(array)
        count = array.shape[0]
        components = int(np.prod(array.shape[1:])) if array.ndim > 1 else 1
        view = {"buffer": 0, "byteOffset": self.size, "byteLength": array.nbytes}
        if target is not None:
            view["target"] = target
        self.buffer_views.append(view)
        data = array.tobytes()
        self.chunks.append(data + b"\0" * (-len(data) % 4))  # keep every view 4-byte aligned
        self.size += len(self.chunks[-1])
        accessor = {"bufferView": len(self.buffer_views) - 1, "componentType": COMPONENT_TYPES[array.dtype],
                    "count": count, "type": accessor_type or ACCESSOR_TYPES[components]}
        if with_bounds:
            flat = array.reshape(count, components)
            accessor["min"] = flat.min(axis=0).tolist()
            accessor["max"] = flat.max(axis=0).tolist()
        self.accessors.append(accessor)
        return len(self.accessors) - 1

    def binary(self) -> bytes:
        return b"".join(self.chunks)


def glb_bytes(document: dict, binary: bytes) -> bytes:
    """The GLB container: 12-byte header, JSON chunk (space padded), BIN chunk (zero padded)."""
    json_bytes = json.dumps(document, separators=(",", ":")).encode("utf-8")
    json_bytes += b" " * (-len(json_bytes) % 4)
    binary += b"\0" * (-len(binary) % 4)
    total = 12 + 8 + len(json_bytes) + 8 + len(binary)
    return b"".join([GLB_MAGIC, struct.pack("<II", GLB_VERSION, total),
                     struct.pack("<II", len(json_bytes), CHUNK_JSON), json_bytes,
                     struct.pack("<II", len(binary), CHUNK_BIN), binary])
