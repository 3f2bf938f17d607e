"""The training loss: zero for a perfect prediction, the right weighting, finiteness."""

import pytest
import torch

from tode.geometry import normals_from_depth
from tode.losses import DEFAULT_BETA, UNMASKED_WEIGHT, DistillLoss, TodeLoss
from tode.metrics import frame_metrics

K = torch.tensor([[200.0, 0.0, 31.5], [0.0, 200.0, 23.5], [0.0, 0.0, 1.0]])


def _scene() -> tuple[torch.Tensor, torch.Tensor]:
    v, u = torch.meshgrid(torch.arange(48.0), torch.arange(64.0), indexing="ij")
    gt = (0.8 + 0.002 * u + 0.001 * v)[None, None].repeat(2, 1, 1, 1)
    mask = torch.zeros_like(gt, dtype=torch.bool)
    mask[:, :, 10:30, 20:40] = True
    return gt, mask


def test_perfect_prediction_leaves_only_the_authors_border_constant() -> None:
    gt, mask = _scene()
    pred = gt.clone().requires_grad_(True)
    out = TodeLoss()(pred, gt, mask, K)
    out["loss"].backward()
    # the authors' sets keep the last row and column, whose forward-difference normals are
    # zero: each scores 1 - cos = 1 in the all-valid term whatever the prediction
    h, w = gt.shape[-2:]
    border = (h + w - 1) / (h * w)
    assert out["depth"].item() == pytest.approx(0.0, abs=1e-7)
    assert out["normal"].item() == pytest.approx(UNMASKED_WEIGHT * border, rel=1e-4)
    assert out["loss"].item() == pytest.approx(DEFAULT_BETA * UNMASKED_WEIGHT * border, rel=1e-4)
    assert pred.grad.abs().max().item() < 1e-4


def test_depth_term_weighting_matches_hand_computation() -> None:
    gt, mask = _scene()
    pred = gt + 0.1 * mask  # error 0.1 m inside the mask only
    loss = TodeLoss(beta=0.0)
    frac = mask.float().mean().item()
    # masked mean = 0.1; mean over all valid = 0.1 * fraction of masked pixels
    expected = 0.1 + UNMASKED_WEIGHT * 0.1 * frac
    assert loss(pred, gt, mask, K)["loss"].item() == pytest.approx(expected, rel=1e-5)
    l2 = TodeLoss(depth_loss="l2", beta=0.0)(pred, gt, mask, K)["loss"].item()
    assert l2 == pytest.approx(0.01 + UNMASKED_WEIGHT * 0.01 * frac, rel=1e-5)


def test_rmse_loss_is_the_mean_of_per_image_rmse() -> None:
    gt, mask = _scene()
    err = torch.tensor([0.1, 0.3]).view(2, 1, 1, 1)
    pred = gt + err * mask  # image 0 off by 0.1 m in its mask, image 1 by 0.3 m
    frac = mask[0].float().mean().item()
    got = TodeLoss(depth_loss="rmse", beta=0.0)(pred, gt, mask, K)["loss"].item()
    # per image: RMSE 0.1 and 0.3 in the mask, e * sqrt(frac) over all valid pixels
    expected = 0.2 + UNMASKED_WEIGHT * 0.2 * frac ** 0.5
    assert got == pytest.approx(expected, rel=1e-5)
    # an image with an empty mask is left out of the mean, not counted as zero error
    one = mask.clone()
    one[1] = False
    masked_only = TodeLoss(depth_loss="rmse", beta=0.0, unmasked_weight=0.0)
    assert masked_only(pred, gt, one, K)["loss"].item() == pytest.approx(0.1, rel=1e-5)


def test_rmse_loss_agrees_with_the_metric_and_has_a_finite_gradient_at_zero() -> None:
    gt, mask = _scene()
    pred = gt + 0.05 * torch.randn(gt.shape, generator=torch.Generator().manual_seed(0))
    loss = TodeLoss(depth_loss="rmse", beta=0.0, unmasked_weight=0.0)(pred, gt, mask, K)
    rmse = frame_metrics(pred, gt, mask, "transcg")[0][:, 0].mean().item()
    assert loss["loss"].item() == pytest.approx(rmse, rel=1e-4)
    exact = gt.clone().requires_grad_(True)
    TodeLoss(depth_loss="rmse")(exact, gt, mask, K)["loss"].backward()
    assert exact.grad is not None and torch.isfinite(exact.grad).all()


def test_normal_term_sees_a_tilted_prediction_and_is_weighted_by_beta() -> None:
    gt, mask = _scene()
    u = torch.arange(64.0).view(1, 1, 1, 64)
    pred = gt + 0.01 * u  # a differently tilted plane
    no_normal = TodeLoss(beta=0.0)(pred, gt, mask, K)["loss"]
    with_normal = TodeLoss(beta=0.5)(pred, gt, mask, K)
    assert with_normal["normal"] > 0.01
    assert with_normal["loss"].item() == pytest.approx(
        no_normal.item() + 0.5 * with_normal["normal"].item(), rel=1e-5)
    # the normal of the GT plane computed independently: cross of the two tangents
    n = normals_from_depth(gt[:1], K)[0, :, 24, 32]
    assert n[2] > 0 and n.norm().item() == pytest.approx(1.0, rel=1e-5)


def test_finite_on_empty_mask_and_invalid_gt_and_inputs_untouched() -> None:
    gt, mask = _scene()
    pred = gt * 1.1
    gt[:, :, :5] = float("nan")
    gt_copy, pred_copy, K_copy = gt.clone(), pred.clone(), K.clone()
    loss = TodeLoss()
    for m, g in ((torch.zeros_like(mask), gt), (mask, torch.zeros_like(gt)), (mask, gt)):
        out = loss(pred, g, m, K)
        assert torch.isfinite(out["loss"])
    assert torch.equal(pred, pred_copy) and torch.equal(K, K_copy)
    assert torch.equal(torch.isnan(gt), torch.isnan(gt_copy))


def test_gradient_flows_to_the_prediction() -> None:
    gt, mask = _scene()
    pred = (gt * 1.05).requires_grad_(True)
    TodeLoss()(pred, gt, mask, K)["loss"].backward()
    assert pred.grad is not None and pred.grad[mask].abs().sum() > 0
    with pytest.raises(ValueError, match="depth_loss"):
        TodeLoss(depth_loss="huber")


def test_mask_term_is_an_independent_bce_over_valid_gt_and_off_by_default() -> None:
    gt, mask = _scene()
    gt[:, :, :4] = 0.0  # invalid GT rows: left out of the segmentation term
    pred = gt * 1.05
    logit = torch.randn(gt.shape, generator=torch.Generator().manual_seed(1))
    off = TodeLoss()(pred, gt, mask, K)
    assert off["mask"].item() == 0.0
    # a logit given with mask_weight 0 changes nothing, bit for bit
    with_logit = TodeLoss()(pred, gt, mask, K, logit=logit)
    assert all(torch.equal(off[k], with_logit[k]) for k in ("loss", "depth", "normal", "mask"))
    weight = 0.3
    on = TodeLoss(mask_weight=weight)(pred, gt, mask, K, logit=logit)
    valid = gt >= 0.01
    p = torch.sigmoid(logit[valid].double())
    y = mask[valid].double()
    bce = -(y * p.log() + (1 - y) * (1 - p).log()).mean()
    assert on["mask"].item() == pytest.approx(bce.item(), rel=1e-5)
    assert torch.equal(on["depth"], off["depth"]) and torch.equal(on["normal"], off["normal"])
    assert on["loss"].item() == pytest.approx(off["loss"].item() + weight * bce.item(), rel=1e-5)


def test_mask_term_gradient_reaches_the_logit_and_needs_one() -> None:
    gt, mask = _scene()
    logit = torch.zeros(gt.shape, requires_grad=True)
    loss = TodeLoss(mask_weight=1.0)
    loss(gt, gt, mask, K, logit=logit)["loss"].backward()
    assert logit.grad is not None
    assert (logit.grad[mask] < 0).all() and (logit.grad[~mask] > 0).all()
    with pytest.raises(ValueError, match="logit"):
        loss(gt, gt, mask, K)
    with pytest.raises(ValueError, match="mask_weight"):
        TodeLoss(mask_weight=-1.0)


def test_distill_loss_scores_the_student_against_the_teacher() -> None:
    """Depth: per-image RMSE against the teacher's depth (mask + 0.01 x every pixel, the
    frame's invalid GT included: the teacher predicts there); mask: cross-entropy against
    the teacher's probability over the valid GT, computed here by hand."""
    gt, mask = _scene()
    gt[:, :, :4] = 0.0
    g = torch.Generator().manual_seed(2)
    teacher = gt.clone()
    teacher[:, :, :4] = 0.7  # the teacher's depth where the label has none
    pred = teacher + 0.01 * torch.randn(gt.shape, generator=g)
    logit, t_logit = torch.randn(gt.shape, generator=g), torch.randn(gt.shape, generator=g)
    weights = {"depth_weight": 0.5, "mask_weight": 2.0}
    out = DistillLoss("rmse", beta=0.0, **weights)(pred, logit, teacher, t_logit, mask, gt, K)
    sq = (pred - teacher).double().square()

    def rmse(region: torch.Tensor) -> float:
        return float(sum((sq[i][region[i]].mean() + 1e-8).sqrt() for i in range(2)) / 2)

    depth = rmse(mask) + UNMASKED_WEIGHT * rmse(torch.ones_like(mask))
    assert out["depth"].item() == pytest.approx(depth, rel=1e-5)
    valid = gt >= 0.01
    s, p = torch.sigmoid(logit[valid].double()), torch.sigmoid(t_logit[valid].double())
    bce = -(p * s.log() + (1 - p) * (1 - s).log()).mean().item()
    assert out["mask"].item() == pytest.approx(bce, rel=1e-5)
    assert out["loss"].item() == pytest.approx(0.5 * depth + 2.0 * bce, rel=1e-5)


def test_distill_loss_gradient_vanishes_at_the_teacher_and_needs_the_logits() -> None:
    gt, mask = _scene()
    t_logit = torch.randn(gt.shape, generator=torch.Generator().manual_seed(3))
    pred = gt.clone().requires_grad_(True)
    logit = t_logit.clone().requires_grad_(True)
    loss = DistillLoss("rmse", dice_weight=1.0)
    loss(pred, logit, gt, t_logit, mask, gt, K)["loss"].backward()
    # the cross-entropy's gradient is sigmoid(logit) - p = 0; the RMSE's is 0 at 0 error;
    # only the soft Dice, not minimal at a soft target, still pulls the logit
    assert pred.grad.abs().max().item() < 1e-6
    bce_only = t_logit.clone().requires_grad_(True)
    DistillLoss("rmse")(gt, bce_only, gt, t_logit, mask, gt, K)["loss"].backward()
    assert bce_only.grad.abs().max().item() < 1e-9
    moved = (t_logit + 1.0).requires_grad_(True)
    DistillLoss("rmse")(gt, moved, gt, t_logit, mask, gt, K)["loss"].backward()
    assert (moved.grad > 0).all()  # every logit above the teacher's is pushed down
    with pytest.raises(ValueError, match="logits of both"):
        DistillLoss()(gt, None, gt, t_logit, mask, gt, K)
    depth_only = DistillLoss(mask_weight=0.0)(gt, None, gt, None, mask, gt, K)
    assert depth_only["mask"].item() == 0.0
