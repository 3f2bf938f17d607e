"""Geometry: intrinsics under image operations, back-projection, normals, PLY."""

from pathlib import Path

import numpy as np
import pytest
import torch

from tode import geometry as g

K = np.array([[500.0, 0.0, 319.5], [0.0, 480.0, 239.5], [0.0, 0.0, 1.0]])


def _project(K: np.ndarray, p: np.ndarray) -> np.ndarray:
    return np.array([K[0, 0] * p[0] / p[2] + K[0, 2], K[1, 1] * p[1] / p[2] + K[1, 2]])


def test_scale_intrinsics_halving() -> None:
    k2 = g.scale_intrinsics(K, (640, 480), (320, 240))
    assert np.allclose(k2, [[250, 0, 159.75], [0, 240, 119.75], [0, 0, 1]])


def test_flip_and_rotation_move_a_projected_point_like_the_image() -> None:
    w, h = 640, 480
    u, v, z = 100, 50, 1.5  # a point seen at integer pixel (100, 50)
    p = np.array([(u - K[0, 2]) * z / K[0, 0], (v - K[1, 2]) * z / K[1, 1], z])
    # horizontal flip: pixel u -> w - 1 - u for the mirrored point (-x)
    uf, vf = _project(g.flip_intrinsics(K, (w, h)), p * [-1, 1, 1])
    assert (uf, vf) == pytest.approx((w - 1 - u, v))
    uvf = _project(g.flip_intrinsics(K, (w, h), horizontal=False), p * [1, -1, 1])
    assert tuple(uvf) == pytest.approx((u, h - 1 - v))
    # np.rot90 once (counter-clockwise) maps pixel (u, v) to (v, w - 1 - u); the camera
    # rotates with it so the point becomes (y, -x, z)
    image = np.zeros((h, w))
    image[v, u] = 1
    rv, ru = np.argwhere(np.rot90(image))[0]
    ur, vr = _project(g.rotate90_intrinsics(K, (w, h), 1), np.array([p[1], -p[0], p[2]]))
    assert (ur, vr) == pytest.approx((ru, rv))
    four = g.rotate90_intrinsics(K, (w, h), 4)
    assert np.allclose(four, K)


def test_backproject_then_project_is_identity() -> None:
    depth = torch.rand(1, 1, 6, 8) + 0.5
    pts = g.backproject(depth, torch.tensor(K))
    x, y, z = pts[0, :, 4, 5]
    assert z == depth[0, 0, 4, 5]
    assert K[0, 0] * x / z + K[0, 2] == pytest.approx(5.0, abs=1e-4)
    assert K[1, 1] * y / z + K[1, 2] == pytest.approx(4.0, abs=1e-4)


def test_normals_of_a_plane_match_its_equation() -> None:
    # the plane z = 1 + 0.5 x: tangents (1, 0, 0.5) along x and (0, 1, 0) along y, whose
    # cross product is (-0.5, 0, 1)
    h, w = 20, 30
    Kt = torch.tensor([[40.0, 0, 14.5], [0, 40.0, 9.5], [0, 0, 1]])
    u = torch.arange(w, dtype=torch.float64)
    a = (u - 14.5) / 40.0
    z = 1.0 / (1.0 - 0.5 * a)  # z = 1 + 0.5 x with x = a z
    depth = z.view(1, 1, 1, w).repeat(1, 1, h, 1)
    n = g.normals_from_depth(depth, Kt.double())[0, :, 5, 10]
    expected = torch.tensor([-0.5, 0.0, 1.0], dtype=torch.float64)
    expected /= expected.norm()
    assert torch.allclose(n, expected, atol=1e-6)


def test_resize_nearest_follows_floor_rule() -> None:
    x = torch.arange(10.0).view(1, 1, 10)
    out = g.resize_nearest(x, (4, 1))
    assert out.flatten().tolist() == [0.0, 2.0, 5.0, 7.0]  # floor(i * 2.5)


def test_ply_round_trip(tmp_path: Path) -> None:
    depth = np.zeros((4, 5), dtype=np.float32)
    depth[1, 2] = 2.0
    depth[3, 4] = 1.0
    rgb = np.zeros((4, 5, 3), dtype=np.uint8)
    rgb[1, 2] = (255, 0, 10)
    pts, cols = g.pointcloud_from_depth(depth, np.array([[2.0, 0, 2], [0, 2.0, 1], [0, 0, 1]]), rgb)
    path = tmp_path / "cloud.ply"
    g.write_ply(path, pts, cols)
    assert path.read_bytes().startswith(b"ply\nformat binary_little_endian 1.0\n")
    back, back_cols = g.read_ply(path)
    assert back.shape == (2, 3)
    assert np.allclose(back[0], [0.0, 0.0, 2.0]) and tuple(back_cols[0]) == (255, 0, 10)
    assert np.allclose(back[1], [1.0, 1.0, 1.0])


def test_erode_and_dilate_cross() -> None:
    m = torch.zeros(1, 1, 5, 5, dtype=torch.bool)
    m[0, 0, 2, 2] = True
    d = g.dilate_cross(m)
    assert d.sum() == 5 and not d[0, 0, 1, 1]
    assert g.erode_cross(d).sum() == 1
    full = torch.ones(1, 1, 3, 3, dtype=torch.bool)
    assert g.erode_cross(full).sum() == 1  # the image border erodes

