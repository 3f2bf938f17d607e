"""The transparency head's threshold chosen on a split and kept in its bias
(tode.engine.calibrate)."""

from __future__ import annotations

import pytest
import torch

from tode.engine.calibrate import best_logit_shift, calibrate_mask_head
from tode.metrics import mask_counts, pooled_mask_scores
from tode.models import build_model

H, W = 48, 64


def test_the_best_shift_is_the_one_that_reproduces_the_mask() -> None:
    # the mask is exactly where the logit exceeds 1: shifting by -1 gives IoU 1, every
    # other shift tried is worse
    logits = torch.randn(3, 1, H, W, generator=torch.Generator().manual_seed(0)) * 2
    masks = logits > 1.0
    gts = torch.full_like(logits, 0.8)
    shift, table = best_logit_shift(logits, masks, gts)
    assert shift == pytest.approx(-1.0)
    assert table[shift] == pytest.approx(1.0)
    assert all(iou < 1.0 for s, iou in table.items() if s != shift)
    # unscored pixels (GT missing) do not count
    gts[:, :, :, : W // 2] = 0.0
    masks[:, :, :, : W // 2] = ~masks[:, :, :, : W // 2]
    assert best_logit_shift(logits, masks, gts)[0] == pytest.approx(-1.0)


@pytest.mark.parametrize(("inputs", "bias"), [("features", "mask_final.3.bias"),
                                               ("pyramid", "mask_final.fine.3.bias"),
                                               ("pyramid+input", "mask_final.fine.3.bias")])
def test_calibrating_moves_only_the_head_bias_and_reaches_the_best_iou(inputs: str,
                                                                         bias: str) -> None:
    torch.manual_seed(0)
    model = build_model("tode", mask_head=True, mask_head_inputs=inputs).eval()
    generator = torch.Generator().manual_seed(1)
    items = []
    for _ in range(4):
        mask = torch.zeros(1, H, W, dtype=torch.bool)
        mask[:, 10:30, 20:40] = True
        items.append({"rgb": torch.rand(3, H, W, generator=generator),
                      "depth": 0.5 + torch.rand(1, H, W, generator=generator),
                      "depth_gt": torch.full((1, H, W), 0.7), "mask": mask,
                      "K": torch.eye(3), "meta": {"source": "test"}})
    before = {k: v.clone() for k, v in model.state_dict().items()}
    shift, table = calibrate_mask_head(model, items, batch_size=2)
    after = model.state_dict()
    changed = [k for k in before if not torch.equal(before[k], after[k])]
    assert changed == [bias]
    assert torch.allclose(after[bias], before[bias] + shift)
    with torch.no_grad():
        logit = torch.cat([model(i["rgb"][None], i["depth"][None])[:, 1:] for i in items])
    masks = torch.stack([i["mask"] for i in items])
    gts = torch.stack([i["depth_gt"] for i in items])
    iou = pooled_mask_scores(mask_counts(logit, masks, gts))["mask_iou"]
    assert iou == pytest.approx(max(table.values()), abs=1e-6)
