"""The LightningModule: one training and one validation step around any registry model.

Checkpoint contract (read by :func:`tode.models.load_checkpoint`): ``hparams['model']`` is
the model config ({"name": ..., **options}), ``hparams['data_info']`` is {"size": [w, h],
"depth_range": [lo, hi], "rgb_resize": "bilinear"|"area"} (a
:class:`tode.data.preprocess.Preprocessing`), and the network is ``self.model``
(state-dict keys ``model.*``).
Every hyperparameter is a plain dict/list/str/number, so checkpoints load with
``torch.load(weights_only=True)``.
"""

from __future__ import annotations

import math
from typing import Any

import lightning as L
import torch

from tode.losses import TodeLoss
from tode.metrics import METRIC_KEYS, DepthMetrics
from tode.models import build_model


class NonFiniteLossError(RuntimeError):
    """Training produced a NaN or infinite loss (or weights); training stops."""


class TodeModule(L.LightningModule):
    """Step logic only: forward, :class:`~tode.losses.TodeLoss`, AdamW + MultiStepLR
    (stepped once per epoch) and the masked validation metrics of ``protocol``.

    Args:
        model: model config, ``{"name": "tode", **options}`` (see ``build_model``).
        data_info: {"size": [w, h], "depth_range": [lo, hi], "rgb_resize": ...}: the
            preprocessing trained with.
        loss: TodeLoss options (``depth_loss``, ``beta``).
        optim: {"lr", "weight_decay"}.
        schedule: {"milestones", "gamma"}.
        protocol: validation metrics protocol (``transcg``, ``cleargrasp``, ``tode``).
        config: the whole run config, kept in the checkpoint for reference.
    """

    def __init__(self, model: dict[str, Any], data_info: dict[str, Any], loss: dict[str, Any],
                 optim: dict[str, Any], schedule: dict[str, Any], protocol: str = "transcg",
                 config: dict[str, Any] | None = None) -> None:
        super().__init__()
        self.save_hyperparameters()
        self.model = build_model(**model)
        self.loss_fn = TodeLoss(**loss)
        self.val_metrics = DepthMetrics(protocol)

    def forward(self, rgb: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        """rgb (N,3,H,W) [0,1], depth (N,1,H,W) metres -> (N,1,H,W) metres."""
        return self.model(rgb, depth)

    def _losses(self, batch: dict[str, Any]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        pred = self.model(batch["rgb"], batch["depth"])
        return pred, self.loss_fn(pred.float(), batch["depth_gt"], batch["mask"], batch["K"])

    def training_step(self, batch: dict[str, Any], batch_idx: int) -> torch.Tensor:
        _, losses = self._losses(batch)
        loss = losses["loss"]
        if not torch.isfinite(loss):
            raise NonFiniteLossError(
                f"training loss is {loss.item()} at epoch {self.current_epoch}, global step "
                f"{self.global_step} (frames {[m.get('source') for m in batch['meta']]}); "
                "stopping (lower optim.lr, set trainer.gradient_clip, or try precision 32)")
        size = batch["rgb"].shape[0]
        self.log("train/loss", loss, prog_bar=True, on_step=True, on_epoch=True,
                 batch_size=size, sync_dist=True)
        self.log_dict({"train/depth": losses["depth"], "train/normal": losses["normal"]},
                      on_step=True, on_epoch=True, batch_size=size, sync_dist=True)
        return loss

    def validation_step(self, batch: dict[str, Any], batch_idx: int) -> None:
        pred, losses = self._losses(batch)
        self.log("val/loss", losses["loss"], on_epoch=True, batch_size=batch["rgb"].shape[0],
                 sync_dist=True)
        self.val_metrics.update(pred.float(), batch["depth_gt"], batch["mask"])

    def on_validation_epoch_end(self) -> None:
        values = self.val_metrics.compute()
        self.val_metrics.reset()
        logged = {f"val/{key}": (math.inf if math.isnan(values[key]) else values[key])
                  for key in METRIC_KEYS}
        logged["val/frames"] = float(values["frames"])
        logged["val/empty_frames"] = float(values["empty_frames"])
        self.log("val/rmse", logged.pop("val/rmse"), prog_bar=True)
        self.log_dict(logged)

    def configure_optimizers(self) -> dict[str, Any]:
        optim, schedule = self.hparams["optim"], self.hparams["schedule"]
        optimizer = torch.optim.AdamW(self.model.parameters(), lr=optim["lr"],
                                      weight_decay=optim["weight_decay"])
        scheduler = torch.optim.lr_scheduler.MultiStepLR(
            optimizer, milestones=list(schedule["milestones"]), gamma=schedule["gamma"])
        return {"optimizer": optimizer,
                "lr_scheduler": {"scheduler": scheduler, "interval": "epoch", "frequency": 1}}

    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        """Refuse to write weights that are not finite (the last good file is kept)."""
        for name, tensor in self.model.state_dict().items():
            if tensor.is_floating_point() and not torch.isfinite(tensor).all():
                raise NonFiniteLossError(f"weight {name} is not finite at global step "
                                         f"{self.global_step}; checkpoint not written")
