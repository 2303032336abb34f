"""The quadcopter mesh the console draws: generated here, stored as ``web/quadcopter.stl``.

A 40 cm X-frame (the paper's vehicles): a body box, four arms and four rotor discs, in the body
frame (FLU, origin at the centre of mass). ``python -m groundstation.console.mesh [PATH]``
writes the asset again; :func:`load_quadcopter` reads it, or builds the mesh when it is absent
(an installed wheel ships no ``web/``).
"""

from __future__ import annotations

import struct
import sys
from pathlib import Path

import numpy as np

WEB = Path(__file__).resolve().parents[2] / "web"
ASSET = WEB / "quadcopter.stl"

Mesh = tuple[np.ndarray, np.ndarray]
"""(vertices (V, 3) float32, faces (F, 3) uint32)."""


def _box(center: np.ndarray, size: np.ndarray, yaw: float = 0.0) -> Mesh:
    s = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    v = s * size / 2.0
    c, n = np.cos(yaw), np.sin(yaw)
    v = v @ np.array([[c, n, 0.0], [-n, c, 0.0], [0.0, 0.0, 1.0]])
    f = np.array(
        [[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
         [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]]
    )  # fmt: skip
    return v + center, f


def _disc(center: np.ndarray, radius: float, thickness: float, k: int = 20) -> Mesh:
    a = np.linspace(0.0, 2 * np.pi, k, endpoint=False)
    ring = np.stack([radius * np.cos(a), radius * np.sin(a), np.zeros(k)], axis=1)
    up = np.array([0.0, 0.0, thickness / 2])
    top, bot = ring + up, ring - up
    v = np.vstack([top, bot, [[0.0, 0.0, thickness / 2], [0.0, 0.0, -thickness / 2]]]) + center
    ct, cb = 2 * k, 2 * k + 1
    f = []
    for i in range(k):
        j = (i + 1) % k
        f += [[ct, i, j], [cb, k + j, k + i], [i, k + i, k + j], [i, k + j, j]]
    return v, np.array(f)


def quadcopter(span: float = 0.40) -> Mesh:
    """An X quadcopter ``span`` m from rotor centre to rotor centre across the diagonal."""
    parts: list[Mesh] = [_box(np.zeros(3), np.array([0.10, 0.08, 0.05]))]
    r = span / 2.0
    for k in range(4):
        yaw = np.pi / 4 + k * np.pi / 2
        d = np.array([np.cos(yaw), np.sin(yaw), 0.0])
        parts.append(_box(d * r / 2, np.array([r, 0.02, 0.015]), yaw))
        parts.append(_disc(d * r + np.array([0.0, 0.0, 0.02]), 0.085, 0.006))
    vs, fs, off = [], [], 0
    for v, f in parts:
        vs.append(v)
        fs.append(f + off)
        off += len(v)
    return np.vstack(vs).astype(np.float32), np.vstack(fs).astype(np.uint32)


def write_stl(path: Path, mesh: Mesh, name: str = "quadcopter") -> None:
    """Binary STL (facet normals from the winding)."""
    v, f = mesh
    tri = v[f].astype(np.float32)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    rec = np.zeros(len(f), dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
    rec["n"], rec["v"] = n, tri
    header = name.encode()[:80].ljust(80, b" ")
    path.write_bytes(header + struct.pack("<I", len(f)) + rec.tobytes())


def read_stl(path: Path) -> Mesh:
    """A binary STL as (vertices, faces), shared vertices merged."""
    data = path.read_bytes()
    (count,) = struct.unpack_from("<I", data, 80)
    rec = np.frombuffer(
        data, dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")], count=count, offset=84
    )
    tri = rec["v"].reshape(-1, 3)
    uniq, inv = np.unique(tri, axis=0, return_inverse=True)
    return uniq.astype(np.float32), inv.reshape(-1, 3).astype(np.uint32)


def load_quadcopter(path: Path = ASSET) -> Mesh:
    """The asset if it is there, else the generated mesh."""
    try:
        return read_stl(path)
    except (OSError, struct.error, ValueError):
        return quadcopter()


if __name__ == "__main__":
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else ASSET
    write_stl(out, quadcopter())
    print(f"wrote {out}")
