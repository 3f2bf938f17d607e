"""Metrics on small hand-made cases, protocol handling, and the streaming metric."""

import math

import numpy as np
import pytest
import torch

from tode.metrics import PROTOCOLS, DepthMetrics, compute_metrics, frame_metrics


def _frame(h: int = 240, w: int = 320) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    gt = torch.ones(1, 1, h, w)
    return gt.clone(), gt, torch.zeros(1, 1, h, w, dtype=torch.bool)


def test_hand_computed_values_on_four_pixels() -> None:
    pred, gt, mask = _frame()
    # four scored pixels with GT 1.0 m and errors 0, +0.04, -0.08, +0.2 m
    cells = [(0, 0, 1.0), (0, 1, 1.04), (1, 0, 0.92), (1, 1, 1.2)]
    for r, c, v in cells:
        pred[0, 0, r, c] = v
        mask[0, 0, r, c] = True
    got = compute_metrics(pred, gt, mask, protocol="transcg")
    errs = np.array([0.0, 0.04, -0.08, 0.2])
    assert got["rmse"] == pytest.approx(math.sqrt((errs**2).mean()), rel=1e-6)
    assert got["mae"] == pytest.approx(np.abs(errs).mean(), rel=1e-6)
    assert got["rel"] == pytest.approx(np.abs(errs).mean(), rel=1e-6)  # GT is 1 m
    # ratios max(d/d*, d*/d): 1, 1.04, 1/0.92 = 1.087, 1.2
    assert got["delta_105"] == pytest.approx(50.0)
    assert got["delta_110"] == pytest.approx(75.0)
    assert got["delta_125"] == pytest.approx(100.0)
    assert (got["frames"], got["empty_frames"]) == (1, 0)


def test_per_frame_average_not_pixel_average() -> None:
    gt = torch.ones(2, 1, 240, 320)
    pred = gt.clone()
    mask = torch.zeros_like(gt, dtype=torch.bool)
    mask[0, 0, :1, :1] = True  # one pixel with error 0.1
    pred[0, 0, 0, 0] = 1.1
    mask[1, 0, :10, :10] = True  # 100 perfect pixels
    got = compute_metrics(pred, gt, mask)
    assert got["mae"] == pytest.approx(0.05, rel=1e-6)  # (0.1 + 0) / 2 frames


def test_empty_frames_are_excluded_and_counted() -> None:
    pred, gt, mask = _frame()
    pred = pred.repeat(3, 1, 1, 1) * 1.5
    gt = gt.repeat(3, 1, 1, 1)
    mask = mask.repeat(3, 1, 1, 1)
    mask[1] = True
    got = compute_metrics(pred, gt, mask)
    assert (got["frames"], got["empty_frames"]) == (1, 2)
    assert got["mae"] == pytest.approx(0.5, rel=1e-6)
    none = compute_metrics(pred, gt, torch.zeros_like(mask))
    assert none["frames"] == 0 and math.isnan(none["rmse"])


def test_transcg_range_and_invalid_gt_are_excluded() -> None:
    pred, gt, mask = _frame()
    mask[:] = True
    gt[0, 0, 0, :] = 2.0  # beyond 1.5 m
    gt[0, 0, 1, :] = 0.1  # nearer than 0.3 m
    gt[0, 0, 2, :] = float("nan")
    gt[0, 0, 3, :] = 0.0
    pred[0, 0, :4, :] = 5.0  # any error there would show
    got = compute_metrics(pred, gt, mask, protocol="transcg")
    assert got["mae"] == pytest.approx(0.0)
    # under the ClearGrasp protocol the 2 m and 0.1 m rows count (GT > 0 only)
    cg = frame_metrics(pred, gt, mask, protocol="cleargrasp")[0]
    assert cg[0, 2] > 0


def test_resize_to_protocol_size_uses_nearest_rule() -> None:
    # 640x480 with a 2x2-pixel checker of errors: nearest sampling at 320x240 picks the
    # top-left pixel of each 2x2 cell (OpenCV INTER_NEAREST: floor(i * 2))
    gt = torch.ones(1, 1, 480, 640)
    pred = gt.clone()
    pred[..., 1::2, :] = 3.0
    pred[..., :, 1::2] = 3.0
    mask = torch.ones_like(gt, dtype=torch.bool)
    assert compute_metrics(pred, gt, mask, "transcg")["mae"] == pytest.approx(0.0)
    assert PROTOCOLS["tode"].size == (256, 144)


def test_accepts_numpy_and_three_dim_inputs() -> None:
    pred = np.full((2, 48, 64), 1.1, dtype=np.float32)
    gt = np.ones((2, 48, 64), dtype=np.float32)
    mask = np.ones((2, 48, 64), dtype=bool)
    got = compute_metrics(pred, gt, mask, protocol="tode")
    assert got["rmse"] == pytest.approx(0.1, rel=1e-5)
    assert got["delta_105"] == 0.0 and got["delta_110"] == 0.0
    with pytest.raises(ValueError, match="same shape"):
        compute_metrics(pred, gt[:1], mask)
    with pytest.raises(ValueError, match="unknown protocol"):
        compute_metrics(pred, gt, mask, protocol="nyu")


def test_streaming_metric_equals_one_shot() -> None:
    gen = torch.Generator().manual_seed(0)
    gt = torch.rand(6, 1, 60, 80, generator=gen) + 0.4
    pred = gt + torch.randn(6, 1, 60, 80, generator=gen) * 0.05
    mask = torch.rand(6, 1, 60, 80, generator=gen) > 0.5
    mask[4] = False
    metric = DepthMetrics(protocol="transcg")
    for i in range(0, 6, 2):
        metric.update(pred[i:i + 2], gt[i:i + 2], mask[i:i + 2])
    streamed = metric.compute()
    once = compute_metrics(pred, gt, mask, protocol="transcg")
    assert streamed.keys() == once.keys()
    for key in once:
        assert streamed[key] == pytest.approx(once[key], rel=1e-12)


def test_mask_scores_on_a_hand_made_example() -> None:
    from tode.metrics import MASK_KEYS, MaskMetrics, mask_counts, mask_scores, pooled_mask_scores

    h, w = 144, 256  # the cleargrasp protocol's size: nothing is resized
    gt = torch.ones(3, 1, h, w)
    target = torch.zeros(3, 1, h, w, dtype=torch.bool)
    logit = torch.full((3, 1, h, w), -5.0)
    # frame 0: 10 masked pixels in row 0, cols 0-9; predicted cols 4-11 (logit 0 is
    # sigmoid 0.5, which counts as transparent; -0.01 does not): tp 6, fp 2, fn 4
    target[0, 0, 0, :10] = True
    logit[0, 0, 0, 4:12] = 0.0
    logit[0, 0, 0, 12] = -0.01
    # a masked, predicted pixel without valid GT is not scored
    gt[0, 0, 5, 5] = 0.0
    target[0, 0, 5, 5] = True
    logit[0, 0, 5, 5] = 3.0
    # frame 1: nothing masked, 3 predicted: tp 0, fp 3, fn 0; frame 2: nothing at all
    logit[1, 0, 1, :3] = 2.0
    counts = mask_counts(logit, target, gt, "cleargrasp")
    assert counts.tolist() == [[6, 2, 4], [0, 3, 0], [0, 0, 0]]
    per_frame = mask_scores(counts)
    expected0 = [6 / 12, 12 / 18, 6 / 8, 6 / 10]
    assert per_frame[0].tolist() == pytest.approx(expected0)
    assert per_frame[1, :3].tolist() == [0.0, 0.0, 0.0] and math.isnan(per_frame[1, 3])
    assert all(math.isnan(v) for v in per_frame[2].tolist())
    # pooled over pixels: tp 6, fp 5, fn 4
    pooled = [6 / 15, 12 / 21, 6 / 11, 6 / 10]
    assert list(pooled_mask_scores(counts).values()) == pytest.approx(pooled)
    assert tuple(pooled_mask_scores(counts)) == MASK_KEYS
    streaming = MaskMetrics("cleargrasp")
    streaming.update(logit[:1], target[:1], gt[:1])
    streaming.update(logit[1:], target[1:], gt[1:])
    assert list(streaming.compute().values()) == pytest.approx(pooled)
    # the scored pixels' probabilities: every pixel but the one without valid GT
    from tode.metrics import scored_mask_probabilities
    prob, scored_target = scored_mask_probabilities(logit, target, gt, "cleargrasp")
    assert prob.shape == scored_target.shape == (3 * h * w - 1,)
    assert int(scored_target.sum()) == 10  # the unscored pixel had logit 3: the top is 2
    assert float(prob.max()) == pytest.approx(1 / (1 + math.exp(-2)))
    assert int((prob >= 0.5).sum()) == 8 + 3
