"""The LightningModule: one training and one validation step around any registry model.

Checkpoint contract (read by :func:`tode.models.load_checkpoint`): ``hparams['model']`` is
the model config ({"name": ..., **options}), ``hparams['preprocessing']`` the
preprocessing trained with as :meth:`tode.data.preprocess.Preprocessing.to_dict` writes it
({"size": [w, h], "depth_range": [lo, hi], "rgb_resize": "bilinear"|"area"}; checkpoints
written before it was named so hold it as ``hparams['data_info']``), and the network is
``self.model`` (state-dict keys ``model.*``), which carries the value as
``self.model.preprocessing``.
Every hyperparameter is a plain dict/list/str/number, so checkpoints load with
``torch.load(weights_only=True)``.
"""

from __future__ import annotations

import math
from typing import Any

import lightning as L
import torch
from torchmetrics.classification import BinaryAveragePrecision

from tode.data.preprocess import Preprocessing
from tode.errors import InputError
from tode.losses import DEFAULT_BETA, DistillLoss, TodeLoss
from tode.metrics import METRIC_KEYS, DepthMetrics, MaskMetrics, scored_mask_probabilities
from tode.models import build_model, load_checkpoint, split_output
from tode.models.heads import has_mask_head
from tode.models.tode_trans import MASK_HEAD_MODULE

#: probability thresholds of the validation average precision ("val/mask_ap"): binned, so
#: that its state stays (thresholds, 2, 2) whatever the number of pixels, and sums under DDP
AP_THRESHOLDS = 201


class NonFiniteLossError(RuntimeError):
    """Training produced a NaN or infinite loss (or weights); training stops."""


class TodeModule(L.LightningModule):
    """Step logic only: forward, :class:`~tode.losses.TodeLoss`, AdamW + MultiStepLR
    (stepped once per epoch) and the masked validation metrics of ``protocol``; for a
    network with a transparency head (``mask_head``) also the pooled mask IoU.

    Args:
        model: model config, ``{"name": "tode", **options}`` (see ``build_model``).
        preprocessing: the preprocessing trained with, as
            :meth:`~tode.data.preprocess.Preprocessing.to_dict` writes it (checked here).
        loss: TodeLoss options (``depth_loss``, ``beta``, ``mask_weight``).
        optim: {"lr", "weight_decay"}.
        schedule: {"milestones", "gamma"}.
        protocol: validation metrics protocol (``transcg``, ``cleargrasp``, ``tode``).
        config: the whole run config, kept in the checkpoint for reference.
        train_only: names of the network's submodules to train (e.g. ``["mask_final"]``);
            the rest is frozen: no gradient, no weight decay, and its BatchNorm layers
            stay in eval mode, so their running statistics do not move. None trains all.
        distill: knowledge distillation, as ``tode.engine.config.DistillConfig`` holds it
            ({"teacher", "depth_weight", "mask_weight", "dice_weight", "label_weight"}):
            each training step adds :class:`~tode.losses.DistillLoss` against the
            teacher's outputs on the same batch to ``label_weight`` x the usual loss.
            The teacher is frozen and in eval mode, and is not a submodule: it is not in
            the checkpoints. None: off. Validation scores the labels only.

    Raises:
        InputError: a ``train_only`` name is not a submodule of the network; the teacher
            cannot be loaded, was trained with another preprocessing, or lacks the
            transparency head its mask terms need.
    """

    def __init__(self, model: dict[str, Any], preprocessing: dict[str, Any],
                 loss: dict[str, Any], optim: dict[str, Any], schedule: dict[str, Any],
                 protocol: str = "transcg", config: dict[str, Any] | None = None,
                 train_only: list[str] | None = None,
                 distill: dict[str, Any] | None = None) -> None:
        super().__init__()
        self.save_hyperparameters()
        self.model = build_model(**model)
        self.model.preprocessing = Preprocessing.from_dict(preprocessing)
        self.loss_fn = TodeLoss(**loss)
        self.val_metrics = DepthMetrics(protocol)
        self.has_mask_head = has_mask_head(self.model)
        self.val_mask_metrics = MaskMetrics(protocol) if self.has_mask_head else None
        self.val_mask_ap = (BinaryAveragePrecision(thresholds=AP_THRESHOLDS)
                            if self.has_mask_head else None)
        if self.has_mask_head and not (self.loss_fn.mask_weight or self.loss_fn.dice_weight):
            # no loss term reaches the head: freeze it, so that DDP (every trainable
            # parameter must get a gradient) runs and AdamW's weight decay leaves it as it is
            self.model.get_submodule(MASK_HEAD_MODULE).requires_grad_(False)
        self.frozen: list[torch.nn.Module] = []
        if train_only is not None:
            self._freeze_all_but(train_only)
        # only a head that reads the network's input alone is trained: the depth network's
        # forward pass changes no loss term that has a gradient, so training steps skip it
        self.head_only = (train_only == [MASK_HEAD_MODULE] and distill is None
                          and getattr(self.model, "mask_head_reads_input_only", False))
        self.label_weight = 1.0 if distill is None else float(distill["label_weight"])
        self.distill_fn = None if distill is None else DistillLoss(
            loss.get("depth_loss", "l1"), loss.get("beta", DEFAULT_BETA),
            depth_weight=distill["depth_weight"], mask_weight=distill["mask_weight"],
            dice_weight=distill["dice_weight"])
        # held in a list, not as a submodule: its weights stay out of the state dict, the
        # checkpoints and the optimizer
        self._teacher: list[torch.nn.Module] = (
            [] if distill is None else [self._load_teacher(distill["teacher"])])

    def _load_teacher(self, name: str) -> torch.nn.Module:
        """The frozen teacher network of ``name`` (a checkpoint path or a bundled name)."""
        from tode.pretrained import checkpoint_path

        path = checkpoint_path(name)
        teacher = load_checkpoint(path).eval().requires_grad_(False)
        ours = self.model.preprocessing.to_dict()
        if teacher.preprocessing.to_dict() != ours:
            raise InputError(f"{path}: the teacher was trained with preprocessing "
                             f"{teacher.preprocessing.to_dict()}, the config's is {ours}")
        if self.distill_fn.uses_mask and not has_mask_head(teacher):
            raise InputError(f"{path}: the teacher has no transparency head, which "
                             "distill.mask_weight / distill.dice_weight > 0 match")
        return teacher

    def _freeze_all_but(self, names: list[str]) -> None:
        """Freeze every parameter and BatchNorm of the network but those of ``names``."""
        children = dict(self.model.named_children())
        unknown = [name for name in names if name not in children]
        if unknown:
            raise InputError(f"config key 'model.train_only': {', '.join(map(repr, unknown))} "
                             f"is not a submodule of the network ({', '.join(children)})")
        self.frozen = [child for name, child in children.items() if name not in names]
        for child in self.frozen:
            child.requires_grad_(False)
        self.train(self.training)

    def train(self, mode: bool = True) -> TodeModule:
        """As nn.Module.train, but the frozen submodules stay in eval mode."""
        super().train(mode)
        for child in getattr(self, "frozen", ()):
            child.eval()
        return self

    def forward(self, rgb: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        """rgb (N,3,H,W) [0,1], depth (N,1,H,W) metres -> (N,1,H,W) metres, or (N,2,H,W)
        depth + transparency logit for a network with a mask head."""
        return self.model(rgb, depth)

    def _losses(self, batch: dict[str, Any]
                ) -> tuple[torch.Tensor, torch.Tensor | None, dict[str, torch.Tensor]]:
        """The batch's depth (N,1,H,W) metres, transparency logit (N,1,H,W) or None, and
        the loss dict, both in float32."""
        depth, logit = split_output(self.model(batch["rgb"], batch["depth"]))
        depth = depth.float()
        logit = None if logit is None else logit.float()
        losses = self.loss_fn(depth, batch["depth_gt"], batch["mask"], batch["K"], logit=logit)
        return depth, logit, losses

    def _head_losses(self, batch: dict[str, Any]) -> dict[str, torch.Tensor]:
        """The segmentation terms of a training step that trains an input-only transparency
        head alone (``head_only``), without the frozen depth network's forward pass."""
        logit = self.model.mask_logit(batch["rgb"], batch["depth"]).float()
        loss, plain = self.loss_fn.segmentation(logit, batch["mask"], batch["depth_gt"])
        zero = torch.zeros((), device=loss.device)
        return {"loss": loss, "depth": zero, "normal": zero, "mask": plain.detach()}

    def _distilled_losses(self, batch: dict[str, Any]) -> dict[str, torch.Tensor]:
        """A training step's losses with distillation: ``label_weight`` x the label loss
        plus the distillation terms (logged under "distill_*")."""
        depth, logit, losses = self._losses(batch)
        with torch.no_grad():
            t_depth, t_logit = split_output(self._teacher[0](batch["rgb"], batch["depth"]))
        terms = self.distill_fn(depth, logit, t_depth.float(),
                                None if t_logit is None else t_logit.float(),
                                batch["mask"], batch["depth_gt"], batch["K"])
        return {**losses, "loss": self.label_weight * losses["loss"] + terms["loss"],
                **{f"distill_{key}": terms[key] for key in ("depth", "normal", "mask")}}

    def on_fit_start(self) -> None:
        """The teacher to the device Lightning put the network on (it is no submodule, so
        Lightning does not move it), once before training."""
        for teacher in self._teacher:
            teacher.to(self.device)

    def training_step(self, batch: dict[str, Any], batch_idx: int) -> torch.Tensor:
        if self.distill_fn is not None:
            losses = self._distilled_losses(batch)
        else:
            losses = self._head_losses(batch) if self.head_only else self._losses(batch)[2]
        loss = losses["loss"]
        if not torch.isfinite(loss):
            raise NonFiniteLossError(
                f"training loss is {loss.item()} at epoch {self.current_epoch}, global step "
                f"{self.global_step} (frames {[m.get('source') for m in batch['meta']]}); "
                "stopping (lower optim.lr, set trainer.gradient_clip, or try precision 32)")
        size = batch["rgb"].shape[0]
        self.log("train/loss", loss, prog_bar=True, on_step=True, on_epoch=True,
                 batch_size=size, sync_dist=True)
        logged = ({} if self.head_only
                  else {"train/depth": losses["depth"], "train/normal": losses["normal"]})
        if self.has_mask_head:
            logged["train/mask"] = losses["mask"]
        logged |= {f"train/{key}": value for key, value in losses.items()
                   if key.startswith("distill_")}
        self.log_dict(logged, on_step=True, on_epoch=True, batch_size=size, sync_dist=True)
        return loss

    def validation_step(self, batch: dict[str, Any], batch_idx: int) -> None:
        depth, logit, losses = self._losses(batch)
        self.log("val/loss", losses["loss"], on_epoch=True, batch_size=batch["rgb"].shape[0],
                 sync_dist=True)
        self.val_metrics.update(depth, batch["depth_gt"], batch["mask"])
        if self.val_mask_metrics is not None and logit is not None:
            self.val_mask_metrics.update(logit, batch["mask"], batch["depth_gt"])
            prob, target = scored_mask_probabilities(logit, batch["mask"], batch["depth_gt"],
                                                     self.val_mask_metrics.protocol)
            self.val_mask_ap.update(prob, target.long())

    def on_validation_epoch_end(self) -> None:
        values = self.val_metrics.compute()
        self.val_metrics.reset()
        logged = {f"val/{key}": (math.inf if math.isnan(values[key]) else values[key])
                  for key in METRIC_KEYS}
        logged["val/frames"] = float(values["frames"])
        logged["val/empty_frames"] = float(values["empty_frames"])
        if self.val_mask_metrics is not None:
            # pooled over the epoch's scored pixels; NaN when none is masked or predicted
            logged["val/mask_iou"] = self.val_mask_metrics.compute()["mask_iou"]
            self.val_mask_metrics.reset()
            logged["val/mask_ap"] = float(self.val_mask_ap.compute())
            self.val_mask_ap.reset()
        self.log("val/rmse", logged.pop("val/rmse"), prog_bar=True)
        self.log_dict(logged)

    def configure_optimizers(self) -> dict[str, Any]:
        optim, schedule = self.hparams["optim"], self.hparams["schedule"]
        # frozen parameters (train_only, a head without a loss term) get no gradient, which
        # AdamW skips: no step, no weight decay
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
