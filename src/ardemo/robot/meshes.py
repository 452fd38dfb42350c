"""Light copies of the Fetch STL meshes for the browser twin (vertex-clustering decimation).

The gymnasium-robotics STLs hold 31.7k triangles, most of them in parts a few centimetres across
(the e-stop button and the laser: 14.9k). A headset page or console draws the twin with whatever
GL the browser has; with software GL (SwiftShader, as in headless Chromium) those triangles cost
most of a frame. The twin only has to be recognisable and in the right place, so the web app
serves these copies instead: every vertex is snapped to the mean of its cell in a cubic grid of
``cell`` metres, triangles that collapse to a line or a point are dropped, duplicates removed.
Vertices move by at most about one cell diagonal (``cell * sqrt(3)``), so each part keeps its
outline to within a few millimetres; the kinematics and the recorded data never use these copies.

Units: STL coordinates as stored (metres for the Fetch meshes; the URDF's ``scale`` still applies).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..errors import ArdemoError

TWIN_CELL_M = 0.01
"""m: largest grid cell of the twin's meshes (31.7k -> ~8k triangles in all)."""
CELLS_PER_PART = 1 / 0.15
"""A part gets cells of at most 15 % of its smallest bounding-box side, so small parts (the
e-stop, the laser, the wrist) keep their shape: about 7 cells across at least."""


class MeshError(ArdemoError):
    """An STL file that cannot be read."""


def read_stl(data: bytes) -> NDArray[np.float32]:
    """Triangles (n, 3, 3) of a binary or ASCII STL file's bytes."""
    if len(data) >= 84:
        n = int(np.frombuffer(data, "<u4", 1, 80)[0])
        if len(data) == 84 + 50 * n:
            rec = np.frombuffer(data, np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")]), n, 84)
            return np.array(rec["v"], dtype=np.float32)
    text = data.decode("ascii", errors="replace")
    if "vertex" not in text:
        raise MeshError("not an STL file (neither binary nor ASCII with vertices).")
    vals = [line.split()[1:4] for line in text.splitlines() if line.strip().startswith("vertex")]
    try:
        v = np.asarray(vals, dtype=np.float32)
    except ValueError:
        raise MeshError("an ASCII STL vertex line does not hold three numbers.") from None
    if len(v) % 3:
        raise MeshError("an ASCII STL file whose vertex count is not a multiple of 3.")
    return v.reshape(-1, 3, 3)


def write_stl(tris: NDArray[np.floating], header: bytes = b"ardemo twin mesh") -> bytes:
    """Binary STL bytes of triangles (n, 3, 3), with facet normals from the vertex order."""
    tris = np.asarray(tris, dtype=np.float32).reshape(-1, 3, 3)
    nrm = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    length = np.linalg.norm(nrm, axis=1, keepdims=True)
    nrm = np.divide(nrm, length, out=np.zeros_like(nrm), where=length > 0)
    rec = np.zeros(len(tris), np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")]))
    rec["n"], rec["v"] = nrm, tris
    head = header[:80].ljust(80, b" ")
    # a binary STL header must not start with "solid" (readers would take it for ASCII)
    return head + np.uint32(len(tris)).tobytes() + rec.tobytes()


def cluster_decimate(tris: NDArray[np.floating], cell: float) -> NDArray[np.float32]:
    """Vertex-clustering simplification of a triangle soup (n, 3, 3) on a grid of ``cell``.

    Each vertex is replaced by the mean of the vertices in its grid cell; triangles with two
    corners in one cell vanish, repeated triangles are kept once. Winding (so facet normals) is
    kept. A mesh smaller than a cell keeps at least its largest triangle.
    """
    tris = np.asarray(tris, dtype=np.float64).reshape(-1, 3, 3)
    if cell <= 0 or not np.isfinite(cell):
        raise MeshError(f"the decimation cell must be a positive length, got {cell!r}.")
    if len(tris) == 0:
        return tris.astype(np.float32)
    v = tris.reshape(-1, 3)
    keys = np.floor((v - v.min(axis=0)) / cell).astype(np.int64)
    _, inv = np.unique(keys, axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    count = np.bincount(inv)
    rep = np.stack([np.bincount(inv, weights=v[:, k]) for k in range(3)], axis=1) / count[:, None]
    faces = inv.reshape(-1, 3)
    keep = (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 0] != faces[:, 2])
    faces = faces[keep]
    if len(faces) == 0:  # the whole part fits in a cell or two: keep its largest triangle
        area = np.linalg.norm(np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]), axis=1)
        return tris[[int(np.argmax(area))]].astype(np.float32)
    _, first = np.unique(np.sort(faces, axis=1), axis=0, return_index=True)
    faces = faces[np.sort(first)]
    return rep[faces].astype(np.float32)


def part_cell(tris: NDArray[np.floating], cell: float = TWIN_CELL_M) -> float:
    """The grid cell (m) for one part: ``cell``, or less for a part a few cells thin."""
    v = np.asarray(tris, dtype=np.float64).reshape(-1, 3)
    if len(v) == 0:
        return float(cell)
    smallest = float(np.min(v.max(axis=0) - v.min(axis=0)))
    return min(float(cell), smallest / CELLS_PER_PART) if smallest > 0 else float(cell)


def twin_stl(path: Path, cell: float = TWIN_CELL_M) -> bytes:
    """The decimated binary STL of one mesh file, for the browser twin."""
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise MeshError(f"cannot read the mesh {path}: {exc.strerror}.") from None
    tris = read_stl(data)
    return write_stl(cluster_decimate(tris, part_cell(tris, cell)))
