"""The browser twin's light meshes: far fewer triangles, the same shapes within a grid cell."""

from __future__ import annotations

import numpy as np
import pytest

from ardemo.robot.assets import fetch_mesh_dir
from ardemo.robot.meshes import TWIN_CELL_M, MeshError, cluster_decimate, part_cell, read_stl, twin_stl, write_stl
from ardemo.robot.urdf import fetch_urdf, urdf_mesh_files


def _files():
    return [fetch_mesh_dir() / f.rsplit("/", 1)[1] for f in urdf_mesh_files(fetch_urdf())]


def test_twin_meshes_are_light_and_keep_their_shape():
    full = light = 0
    for path in _files():
        a = read_stl(path.read_bytes())
        b = read_stl(twin_stl(path))
        full, light = full + len(a), light + len(b)
        va, vb = a.reshape(-1, 3), b.reshape(-1, 3)
        # the outline: each part spans the same box to within two of its cells; the laser's thin
        # bracket (a 4 cm sliver thinner than 1 mm, inside the base) is the one thing that vanishes
        cell = part_cell(a)
        if path.name != "laser_link.stl":
            assert np.all(np.abs(va.min(0) - vb.min(0)) <= 2 * cell + 1e-6), path.name
            assert np.all(np.abs(va.max(0) - vb.max(0)) <= 2 * cell + 1e-6), path.name
        # every kept vertex is a cell mean: within a cell diagonal of an original vertex
        sub = vb[:: max(1, len(vb) // 200)]
        d = np.min(np.linalg.norm(sub[:, None, :] - va[None, :, :], axis=2), axis=1)
        assert np.all(d <= np.sqrt(3) * cell + 1e-6), path.name
    assert full > 30_000 and light < full / 3


def test_decimation_keeps_winding_and_round_trips_binary_stl():
    # a closed, outward-facing cube of 12 triangles (side 0.1 m): coarse cells leave it unchanged
    c = np.array([[x, y, z] for x in (0, 0.1) for y in (0, 0.1) for z in (0, 0.1)], dtype=np.float32)
    faces = [(0, 1, 3), (0, 3, 2), (4, 6, 7), (4, 7, 5), (0, 4, 5), (0, 5, 1), (2, 3, 7), (2, 7, 6), (0, 2, 6), (0, 6, 4), (1, 5, 7), (1, 7, 3)]
    cube = c[np.array(faces)]
    out = cluster_decimate(cube, 0.01)
    assert out.shape == (12, 3, 3) and np.allclose(out, cube, atol=1e-6)
    back = read_stl(write_stl(out))
    assert np.allclose(back, cube, atol=1e-6)
    # a cell larger than the part: the largest triangle survives, nothing degenerate is drawn
    tiny = cluster_decimate(cube, 1.0)
    assert len(tiny) == 1
    with pytest.raises(MeshError):
        cluster_decimate(cube, 0.0)
    with pytest.raises(MeshError):
        read_stl(b"not a mesh")
