"""Independent re-statements of the TODE-Trans authors' training objective, TransCG
preprocessing and metric code, written from the reference note
(../shared/reference/tode-architecture.md, "Loss as their code computes it",
"Training as their configs set it") in their terms, not from tode. The paper-mode tests
compare tode against these, as tests/official_reference.py does for the network.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import torch
import torch.nn.functional as F

GT_MIN = 0.01
UNMASKED = 0.01
NET_W, NET_H = 320, 240
CAM_W, CAM_H = 1280, 720
METRIC_H, METRIC_W = 144, 256
EPS = 1e-8
CROSS = np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]], dtype=np.uint8)


def _masked_mean(values: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    return (values * mask).sum() / mask.sum()


def _points(depth: torch.Tensor, K: torch.Tensor) -> torch.Tensor:
    """(N,H,W) depth, (N,3,3) K -> (N,H,W,3) points at integer pixel indices."""
    n, h, w = depth.shape
    v, u = torch.meshgrid(torch.arange(h, dtype=depth.dtype), torch.arange(w, dtype=depth.dtype),
                          indexing="ij")
    fx, fy = K[:, 0, 0].view(n, 1, 1), K[:, 1, 1].view(n, 1, 1)
    cx, cy = K[:, 0, 2].view(n, 1, 1), K[:, 1, 2].view(n, 1, 1)
    return torch.stack([(u - cx) * depth / fx, (v - cy) * depth / fy, depth], dim=-1)


def _normals(depth: torch.Tensor, K: torch.Tensor) -> torch.Tensor:
    p = _points(depth, K)
    dx = torch.cat([p[:, :, 1:] - p[:, :, :-1], torch.zeros_like(p[:, :, :1])], dim=2)
    dy = torch.cat([p[:, 1:] - p[:, :-1], torch.zeros_like(p[:, :1])], dim=1)
    return F.normalize(torch.cross(dx, dy, dim=-1), dim=-1, eps=EPS)


def authors_loss(pred: torch.Tensor, gt: torch.Tensor, mask: torch.Tensor, K: torch.Tensor,
                 beta: float = 0.1) -> torch.Tensor:
    """Their criterion on (N,H,W) pred, gt (metres), mask (bool) and (N,3,3) K at this
    size: masked L1 + 0.01 x all-valid L1, plus beta x the same for 1 - cosine of the
    normals, over the pixel sets NOT cv2.dilate(gt < 0.01, cross) (and the mask)."""
    valid = gt >= GT_MIN
    invalid = (~valid).numpy().astype(np.uint8)
    valid_n = torch.from_numpy(np.stack([cv2.dilate(m, CROSS) == 0 for m in invalid]))
    masked = mask & valid
    l1 = (pred - gt).abs()
    depth = _masked_mean(l1, masked) + UNMASKED * _masked_mean(l1, valid)
    cos = 1 - F.cosine_similarity(_normals(pred, K), _normals(gt, K), dim=-1)
    normal = _masked_mean(cos, mask & valid_n) + UNMASKED * _masked_mean(cos, valid_n)
    return depth + beta * normal


def authors_transcg_frame(folder: Path, camera: int, K_full: np.ndarray, scale: float,
                          scene_type: str) -> dict[str, np.ndarray]:
    """Their TransCG loader at 320x240, depth range [0, 10] m: colour read as float RGB and
    resized bilinearly, depth, GT and mask nearest, K scaled from 1280x720 to 320x240,
    mask = gt-mask AND valid GT (cluttered) or all valid GT (isolated)."""
    bgr = cv2.imread(str(folder / f"rgb{camera}.png"), cv2.IMREAD_COLOR)
    rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB).astype(np.float32)
    rgb = cv2.resize(rgb, (NET_W, NET_H), interpolation=cv2.INTER_LINEAR) / 255.0

    def depth_file(name: str) -> np.ndarray:
        units = cv2.imread(str(folder / name), cv2.IMREAD_UNCHANGED).astype(np.float32)
        d = cv2.resize(units / scale, (NET_W, NET_H), interpolation=cv2.INTER_NEAREST)
        d[(d < 0.0) | (d > 10.0)] = 0.0
        return d

    depth = depth_file(f"depth{camera}.png")
    gt = depth_file(f"depth{camera}-gt.png")
    gt_mask = cv2.imread(str(folder / f"depth{camera}-gt-mask.png"), cv2.IMREAD_UNCHANGED)
    gt_mask = cv2.resize(gt_mask, (NET_W, NET_H), interpolation=cv2.INTER_NEAREST) > 0
    mask = (gt_mask if scene_type == "cluttered" else np.ones_like(gt_mask)) & (gt > 0)
    K = K_full.astype(np.float64).copy()
    K[0, 0] *= NET_W / CAM_W
    K[0, 2] *= NET_W / CAM_W
    K[1, 1] *= NET_H / CAM_H
    K[1, 2] *= NET_H / CAM_H
    return {"rgb": rgb.transpose(2, 0, 1), "depth": depth, "depth_gt": gt, "mask": mask, "K": K}


def scene_type(root: Path, scene: str) -> str:
    return json.loads((root / scene / "metadata.json").read_text())["type"]


def authors_metrics(pred: torch.Tensor, gt: torch.Tensor, mask: torch.Tensor
                    ) -> dict[str, float]:
    """Their utils/metrics.py on (N,H,W) pred, gt (metres) and mask: resize to 144x256 with
    torchvision's nearest, per frame sum / (count + 1e-8) over mask AND GT > 0, mean over
    frames (an empty frame scores 0 everywhere and counts)."""
    def resize(x: torch.Tensor) -> torch.Tensor:
        return F.interpolate(x[:, None].double(), size=(METRIC_H, METRIC_W), mode="nearest")[:, 0]

    pred, gt, m = resize(pred), resize(gt), resize(mask.double()) > 0
    zone = (m & (gt > 0)).double()
    count = zone.sum(dim=(1, 2)) + EPS
    err = (pred - gt) * zone
    gt_safe = torch.where(zone > 0, gt, torch.ones_like(gt))
    ratio = torch.maximum(pred / gt_safe, gt_safe / pred)
    out = {
        "rmse": (err.square().sum(dim=(1, 2)) / count).sqrt(),
        "rel": ((err.abs() / gt_safe).sum(dim=(1, 2))) / count,
        "mae": err.abs().sum(dim=(1, 2)) / count,
    }
    for t, key in ((1.05, "delta_105"), (1.10, "delta_110"), (1.25, "delta_125")):
        out[key] = 100.0 * ((ratio < t).double() * zone).sum(dim=(1, 2)) / count
    return {k: float(v.mean()) for k, v in out.items()}
