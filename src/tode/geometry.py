"""Camera geometry: intrinsics under image operations, back-projection, normals, PLY.

Conventions (used everywhere in tode):
- ``K`` is the 3x3 pinhole matrix ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` in pixels of
  the image as stored, with pixel centres at integer indices (u = column, v = row).
- Sizes are ``(width, height)`` in pixels.
- Depth is planar z in metres; 0 means missing.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from tode.fileio import atomic_path

if TYPE_CHECKING:  # the functions on tensors import torch (tode complete needs none)
    import torch

#: normals of zero-length cross products are left at 0 rather than divided by 0
NORMAL_EPS = 1e-8


def _as_matrix(K: np.ndarray | Sequence[Sequence[float]]) -> np.ndarray:
    K = np.array(K, dtype=np.float64)
    if K.shape != (3, 3):
        raise ValueError(f"intrinsics must be a 3x3 matrix, got shape {K.shape}")
    return K


def scale_intrinsics(K: np.ndarray, src_size: tuple[int, int], dst_size: tuple[int, int]
                     ) -> np.ndarray:
    """K for an image resized from ``src_size`` to ``dst_size`` (both (width, height)).

    fx, cx scale by W/W0 and fy, cy by H/H0 (the convention of the public datasets'
    tools, see datasets.md). Returns a new float64 array.
    """
    K = _as_matrix(K).copy()
    sx = dst_size[0] / src_size[0]
    sy = dst_size[1] / src_size[1]
    K[0, 0] *= sx
    K[0, 2] *= sx
    K[1, 1] *= sy
    K[1, 2] *= sy
    return K


def crop_intrinsics(K: np.ndarray, left: int, top: int) -> np.ndarray:
    """K for the crop whose top-left corner is pixel (left, top) of the original."""
    K = _as_matrix(K).copy()
    K[0, 2] -= left
    K[1, 2] -= top
    return K


def flip_intrinsics(K: np.ndarray, size: tuple[int, int], horizontal: bool = True) -> np.ndarray:
    """K for an image of ``size`` (width, height) flipped left-right (or up-down).

    A horizontal flip maps column u to W - 1 - u, so cx -> W - 1 - cx; the focal length
    keeps its sign (the flipped image is a valid pinhole image of a mirrored scene).
    """
    K = _as_matrix(K).copy()
    width, height = size
    if horizontal:
        K[0, 2] = width - 1 - K[0, 2]
    else:
        K[1, 2] = height - 1 - K[1, 2]
    return K


def rotate90_intrinsics(K: np.ndarray, size: tuple[int, int], k: int = 1) -> np.ndarray:
    """K for an image of ``size`` (width, height) rotated by ``k`` x 90 degrees
    counter-clockwise, as ``np.rot90(image, k)`` does.

    One counter-clockwise turn maps pixel (u, v) to (v, W - 1 - u): fx and fy swap,
    cx' = cy and cy' = W - 1 - cx.
    """
    K = _as_matrix(K).copy()
    width, height = size
    for _ in range(k % 4):
        fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
        K[0, 0], K[1, 1] = fy, fx
        K[0, 2], K[1, 2] = cy, width - 1 - cx
        width, height = height, width
    return K


def intrinsics_from_fov(size: tuple[int, int], fov_x: float, fov_y: float) -> np.ndarray:
    """K from horizontal and vertical fields of view (radians), principal point at the
    image centre (W/2, H/2), as ClearGrasp's tools compute it."""
    width, height = size
    fx = (width / 2) / np.tan(fov_x / 2)
    fy = (height / 2) / np.tan(fov_y / 2)
    return np.array([[fx, 0, width / 2], [0, fy, height / 2], [0, 0, 1]], dtype=np.float64)


def _batched_K(K: torch.Tensor, n: int) -> torch.Tensor:
    if K.dim() == 2:
        K = K.unsqueeze(0).expand(n, 3, 3)
    if K.shape != (n, 3, 3):
        raise ValueError(f"intrinsics must be (3,3) or ({n},3,3), got {tuple(K.shape)}")
    return K


def backproject(depth: torch.Tensor, K: torch.Tensor) -> torch.Tensor:
    """Camera-frame points of every pixel.

    Args:
        depth: (N,1,H,W) planar depth in metres.
        K: (N,3,3) or (3,3) intrinsics in pixels.

    Returns:
        (N,3,H,W) x, y, z in metres, with x = (u - cx) z / fx, y = (v - cy) z / fy at
        integer pixel indices u (column), v (row).
    """
    import torch

    n, _, h, w = depth.shape
    K = _batched_K(K.to(depth.dtype), n)
    v, u = torch.meshgrid(torch.arange(h, device=depth.device, dtype=depth.dtype),
                          torch.arange(w, device=depth.device, dtype=depth.dtype), indexing="ij")
    fx = K[:, 0, 0].view(n, 1, 1, 1)
    fy = K[:, 1, 1].view(n, 1, 1, 1)
    cx = K[:, 0, 2].view(n, 1, 1, 1)
    cy = K[:, 1, 2].view(n, 1, 1, 1)
    x = (u - cx) * depth / fx
    y = (v - cy) * depth / fy
    return torch.cat([x, y, depth], dim=1)


def normals_from_points(points: torch.Tensor) -> torch.Tensor:
    """Unit normals from (N,3,H,W) points by forward differences.

    dx = P[:, :, v, u+1] - P[:, :, v, u] (last column 0), dy likewise along rows (last row
    0); normal = cross(dx, dy) / max(|cross|, NORMAL_EPS), the authors' convention: with x
    right, y down and z forward, a surface facing the camera gets a POSITIVE z component.
    Returns (N,3,H,W).
    """
    import torch

    dx = torch.zeros_like(points)
    dy = torch.zeros_like(points)
    dx[:, :, :, :-1] = points[:, :, :, 1:] - points[:, :, :, :-1]
    dy[:, :, :-1, :] = points[:, :, 1:, :] - points[:, :, :-1, :]
    normal = torch.cross(dx, dy, dim=1)
    return normal / normal.norm(dim=1, keepdim=True).clamp_min(NORMAL_EPS)


def normals_from_depth(depth: torch.Tensor, K: torch.Tensor) -> torch.Tensor:
    """Unit surface normals (N,3,H,W) of a (N,1,H,W) depth map in metres (see
    :func:`normals_from_points`)."""
    return normals_from_points(backproject(depth, K))


def resize_nearest(image: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """Nearest-neighbour resize of (..., H, W) to ``size`` (width, height) with OpenCV's
    ``INTER_NEAREST`` rule: source index = floor(dst_index * src / dst)."""
    import torch

    width, height = size
    h, w = image.shape[-2:]
    if (w, h) == (width, height):
        return image
    rows = np.minimum(np.floor(np.arange(height) * (h / height)).astype(np.int64), h - 1)
    cols = np.minimum(np.floor(np.arange(width) * (w / width)).astype(np.int64), w - 1)
    rows_t = torch.as_tensor(rows, device=image.device)
    cols_t = torch.as_tensor(cols, device=image.device)
    return image.index_select(-2, rows_t).index_select(-1, cols_t)


def pointcloud_from_depth(depth: np.ndarray, K: np.ndarray, rgb: np.ndarray | None = None
                          ) -> tuple[np.ndarray, np.ndarray | None]:
    """Points (M,3) float32 metres (camera frame) of the valid (> 0, finite) pixels of an
    (H,W) depth map, and their (M,3) uint8 colours from an (H,W,3) RGB image if given."""
    depth = np.asarray(depth, dtype=np.float32)
    if depth.ndim != 2:
        raise ValueError(f"depth must be (H,W), got shape {depth.shape}")
    # numpy, as backproject computes it (float32): writing a point cloud needs no torch
    K = _as_matrix(K).astype(np.float32)
    valid = np.isfinite(depth) & (depth > 0)
    colors = None
    if rgb is not None:
        rgb = np.asarray(rgb)
        if rgb.shape[:2] != depth.shape:
            raise ValueError(f"colour {rgb.shape[:2]} and depth {depth.shape} sizes differ")
        # rows of the (H*W, C) view: 8x faster than rgb[valid] on a 1280x720 frame
        colors = rgb.reshape(valid.size, -1).compress(valid.ravel(), axis=0).astype(np.uint8)
    # the valid pixels only, each with the same float32 operations as the whole grid; the
    # pixel coordinates picked from broadcast grids (np.nonzero took 8 ms at 1280x720)
    h, w = depth.shape
    u = np.broadcast_to(np.arange(w, dtype=np.float32), (h, w))[valid]
    v = np.broadcast_to(np.arange(h, dtype=np.float32)[:, None], (h, w))[valid]
    z = depth[valid]
    pts = np.empty((z.size, 3), np.float32)
    pts[:, 0] = (u - K[0, 2]) * z / K[0, 0]
    pts[:, 1] = (v - K[1, 2]) * z / K[1, 1]
    pts[:, 2] = z
    return pts, colors


def write_ply(path: str | os.PathLike[str], points: np.ndarray,
              colors: np.ndarray | None = None) -> None:
    """Write a binary little-endian PLY with x y z (float32, metres) and, when given,
    red green blue (uint8). Written atomically."""
    points = np.asarray(points, dtype="<f4").reshape(-1, 3)
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    header = ["ply", "format binary_little_endian 1.0", f"element vertex {len(points)}",
              "property float x", "property float y", "property float z"]
    if colors is not None:
        colors = np.asarray(colors, dtype=np.uint8).reshape(-1, 3)
        if len(colors) != len(points):
            raise ValueError(f"{len(points)} points but {len(colors)} colours")
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
        header += ["property uchar red", "property uchar green", "property uchar blue"]
    header.append("end_header")
    record = np.empty(len(points), dtype=fields)
    record["x"], record["y"], record["z"] = points[:, 0], points[:, 1], points[:, 2]
    if colors is not None:
        record["red"], record["green"], record["blue"] = colors[:, 0], colors[:, 1], colors[:, 2]
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        fh.write(("\n".join(header) + "\n").encode("ascii"))
        fh.flush()  # tofile writes to the descriptor, past the buffer
        record.tofile(fh)


def read_ply(path: str | os.PathLike[str]) -> tuple[np.ndarray, np.ndarray | None]:
    """Read a PLY written by :func:`write_ply`: (M,3) float32 points, (M,3) uint8 colours
    or None."""
    with open(path, "rb") as fh:
        header = []
        while True:
            line = fh.readline().decode("ascii").strip()
            header.append(line)
            if line == "end_header":
                break
        count = next(int(h.split()[-1]) for h in header if h.startswith("element vertex"))
        has_color = any(h.endswith(" red") for h in header)
        fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
        if has_color:
            fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
        record = np.frombuffer(fh.read(), dtype=fields, count=count)
    points = np.stack([record["x"], record["y"], record["z"]], axis=1)
    if not has_color:
        return points, None
    return points, np.stack([record["red"], record["green"], record["blue"]], axis=1)


def erode_cross(mask: torch.Tensor) -> torch.Tensor:
    """Erode a (N,1,H,W) bool mask with a 3x3 cross; pixels outside the image count as
    False."""
    return ~dilate_cross(~mask, outside=True)


def dilate_cross(mask: torch.Tensor, outside: bool = False) -> torch.Tensor:
    """Dilate a (N,1,H,W) bool mask with a 3x3 cross."""
    import torch
    import torch.nn.functional as F

    padded = F.pad(mask.float(), (1, 1, 1, 1), value=float(outside))
    cross = torch.tensor([[0.0, 1.0, 0.0], [1.0, 1.0, 1.0], [0.0, 1.0, 0.0]],
                         device=mask.device).view(1, 1, 3, 3)
    return F.conv2d(padded, cross) > 0
