"""Build the Lightning Trainer from a config and run it (DDP, precision, checkpoints, logs).

Run folder layout::

    <run_dir>/config.yaml            the resolved config (dataset roots are not in it)
    <run_dir>/checkpoints/last.ckpt  the latest state (resume from it)
    <run_dir>/checkpoints/best.ckpt  the lowest validation masked RMSE
    <run_dir>/tensorboard/version_N  TensorBoard events, one version per launch
    <run_dir>/csv/version_N          metrics.csv, one version per launch
"""

from __future__ import annotations

import errno
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from datetime import timedelta
from pathlib import Path
from typing import Any

import lightning as L
import torch
import yaml
from lightning.pytorch.callbacks import Callback, LearningRateMonitor, ModelCheckpoint
from lightning.pytorch.loggers import CSVLogger, TensorBoardLogger
from lightning.pytorch.plugins.io import TorchCheckpointIO
from lightning.pytorch.utilities import rank_zero_only

from tode.engine.config import MONITORS, TrainConfig, config_to_dict
from tode.engine.datamodule import TodeDataModule
from tode.engine.module import NonFiniteLossError, TodeModule
from tode.errors import InputError
from tode.fileio import atomic_path, check_writable, write_text_atomic
from tode.models import load_checkpoint
from tode.models.heads import has_mask_head
from tode.models.tode_trans import SAME_WEIGHTS_RESIDUAL
from tode.names import MASK_HEAD_INPUTS_OPTION, MASK_HEAD_OPTION
from tode.pretrained import checkpoint_path

CHECKPOINT_DIR = "checkpoints"
LAST = "last"
BEST = "best"
#: validation batches run before training as a smoke test of the validation code
SANITY_VAL_STEPS = 1


class TrainingError(RuntimeError):
    """Training stopped for a reason the user must act on (the message says which)."""


class AtomicCheckpointIO(TorchCheckpointIO):
    """Lightning's torch checkpoint writer, but atomic: the file is written beside its
    target and renamed onto it, so a kill or full disk never leaves a truncated
    ``last.ckpt`` (Lightning writes in place). Write failures become one clear error."""

    def save_checkpoint(self, checkpoint: dict[str, Any], path: str | os.PathLike[str],
                        storage_options: Any | None = None) -> None:
        try:
            with atomic_path(path) as tmp:
                super().save_checkpoint(checkpoint, tmp, storage_options)
        except OSError as err:
            why = "disk full" if err.errno == errno.ENOSPC else (err.strerror or str(err))
            raise TrainingError(f"{path}: cannot write checkpoint ({why}); the previous "
                                "checkpoint is kept") from err


class LastCheckpoint(Callback):
    """Write ``last.ckpt`` at every training-epoch end (after validation) and, when asked,
    every ``every_n_steps`` optimiser steps.

    Our own because Lightning 2.6's ``ModelCheckpoint(save_last=True)`` writes "last" only
    in a step where a top-k checkpoint was written too, so a run whose validation stopped
    improving would resume from an old step.
    """

    def __init__(self, path: Path, every_n_steps: int | None = None) -> None:
        self.path = path
        self.every_n_steps = every_n_steps

    def _save(self, trainer: L.Trainer) -> None:
        if not trainer.sanity_checking:
            trainer.save_checkpoint(self.path, weights_only=False)  # the full state, to resume

    def on_train_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self._save(trainer)

    def on_train_batch_end(self, trainer: L.Trainer, pl_module: L.LightningModule,
                           outputs: Any, batch: Any, batch_idx: int) -> None:
        if self.every_n_steps and trainer.global_step % self.every_n_steps == 0:
            self._save(trainer)


@dataclass
class TrainResult:
    """What a run left: its folder, checkpoints and final counters."""

    run_dir: Path
    last_checkpoint: Path
    best_checkpoint: Path | None
    #: the best checkpoint's validation score, ``monitor`` (``trainer.monitor``)
    best_score: float | None
    monitor: str
    global_step: int
    epoch: int


@rank_zero_only
def print_rank_zero(text: str) -> None:
    """Print ``text`` from the first process only, so a DDP run says it once."""
    print(text, flush=True)


def resume_path(run_dir: Path, resume: str | None) -> Path | None:
    """``None`` -> start fresh; ``"auto"`` -> ``<run_dir>/checkpoints/last.ckpt`` when it
    exists (else fresh); a path -> that file (InputError if missing)."""
    if resume is None:
        return None
    if resume == "auto":
        last = run_dir / CHECKPOINT_DIR / f"{LAST}.ckpt"
        return last if last.is_file() else None
    path = Path(resume)
    if not path.is_file():
        raise InputError(f"{path}: checkpoint to resume from not found")
    return path


def checkpoint_step(path: Path) -> tuple[int, int]:
    """(epoch, global_step) recorded in a Lightning checkpoint."""
    obj = torch.load(path, map_location="cpu", weights_only=True)
    return int(obj.get("epoch", 0)), int(obj.get("global_step", 0))


def build_module(config: TrainConfig) -> TodeModule:
    """The LightningModule of ``config`` (plain-dict hyperparameters)."""
    plain = config_to_dict(config)
    return TodeModule(
        model={"name": config.model.name, **config.model.options},
        preprocessing=config.data.preprocessing.to_dict(),
        loss=plain["loss"], optim=plain["optim"], schedule=plain["schedule"],
        protocol=config.eval.protocol, config=plain, train_only=config.model.train_only,
        distill=plain["distill"] if config.distill.teacher is not None else None)


#: the model option whose fill variants run the same weights
RESIDUAL_OPTION = "residual"


def adds_mask_head(source: Mapping[str, Any], wanted: Mapping[str, Any]) -> bool:
    """Whether model config ``wanted`` is ``source`` plus the transparency head: the same
    name and other options, ``mask_head`` true in ``wanted`` and absent or false in
    ``source`` (the head's own options, such as ``mask_head_inputs``, may differ, and so
    may a ``residual`` that runs the same weights, :data:`SAME_WEIGHTS_RESIDUAL`)."""
    def others(config: Mapping[str, Any]) -> dict[str, Any]:
        out = {k: v for k, v in config.items()
               if k not in (MASK_HEAD_OPTION, MASK_HEAD_INPUTS_OPTION)}
        residual = out.get(RESIDUAL_OPTION)
        if isinstance(residual, str):
            out[RESIDUAL_OPTION] = SAME_WEIGHTS_RESIDUAL.get(residual, residual)
        return out

    return (has_mask_head(wanted) and not has_mask_head(source)
            and others(source) == others(wanted))


def init_weights(module: TodeModule, init: str, partial: bool = False) -> None:
    """Load the weights of checkpoint (or bundled model name) ``init`` into ``module``.

    The checkpoint's network must be the config's, or the config's without the
    transparency head (fine-tuning into a head): then every depth weight is loaded, the
    head's (``mask_final.*``) keep their fresh initialisation and one line names them.
    With ``partial`` (``model.init_partial``) any network of the same registry name is
    accepted and only the tensors whose names and shapes both networks share are loaded.

    Raises:
        InputError: no such file or name, or its network is not the config's (with
            ``partial``: another registry name, or no tensor shared).
    """
    path = checkpoint_path(init)
    source = load_checkpoint(path)
    wanted = module.hparams["model"]
    if partial:
        _init_shared(module, path, source.model_config, wanted, source.state_dict())
        return
    if source.model_config == wanted:
        module.model.load_state_dict(source.state_dict())
        print_rank_zero(f"starting from the weights of {path}")
        return
    if not adds_mask_head(source.model_config, wanted):
        raise InputError(f"{path}: model.init holds {source.model_config}, but the config "
                         f"trains {wanted}")
    # the same network but for the head, so the keys it lacks are the head's (mask_final.*)
    state = source.state_dict()
    new = sorted(set(module.model.state_dict()) - set(state))
    module.model.load_state_dict(state, strict=False)
    print_rank_zero(f"starting from the weights of {path} (model without the transparency "
                    f"head); newly initialised: {', '.join(new)}")


def _init_shared(module: TodeModule, path: Path, source_config: Mapping[str, Any],
                 wanted: Mapping[str, Any], state: dict[str, torch.Tensor]) -> None:
    """Load the tensors of ``state`` (from a ``source_config`` network) whose names and
    shapes ``module``'s network (the config's ``wanted``) has."""
    if source_config.get("name") != wanted.get("name"):
        raise InputError(f"{path}: model.init holds a {source_config.get('name')!r} network, "
                         f"but the config trains {wanted.get('name')!r} (init_partial loads "
                         f"the shared tensors of the same kind of network)")
    own = module.model.state_dict()
    shared = {k: v for k, v in state.items() if k in own and own[k].shape == v.shape}
    if not shared:
        raise InputError(f"{path}: model.init shares no tensor of the same name and shape "
                         f"with the config's network")
    module.model.load_state_dict(shared, strict=False)
    print_rank_zero(f"starting from {len(shared)} of the {len(own)} tensors of the network "
                    f"from {path} (model.init_partial); {len(own) - len(shared)} newly "
                    f"initialised")


def build_trainer(config: TrainConfig, run_dir: Path, *, progress: bool = True,
                  callbacks: Sequence[Callback] = ()) -> L.Trainer:
    """A Trainer with our checkpoints, loggers and the config's devices and precision."""
    t = config.trainer
    ckpt_dir = run_dir / CHECKPOINT_DIR
    checkpoints: list[Callback] = [
        ModelCheckpoint(dirpath=ckpt_dir, filename=BEST, monitor=t.monitor,
                        mode=MONITORS[t.monitor],
                        save_top_k=1, auto_insert_metric_name=False,
                        enable_version_counter=False),
        LastCheckpoint(ckpt_dir / f"{LAST}.ckpt", t.checkpoint_every_n_steps)]
    loggers = [TensorBoardLogger(save_dir=run_dir, name="tensorboard"),
               CSVLogger(save_dir=run_dir, name="csv")]
    return L.Trainer(
        max_epochs=t.epochs, max_steps=t.max_steps if t.max_steps is not None else -1,
        max_time=timedelta(minutes=t.max_minutes) if t.max_minutes is not None else None,
        accelerator=t.accelerator, devices=t.devices, strategy=t.strategy, num_nodes=t.nodes,
        precision=t.precision, gradient_clip_val=t.gradient_clip,
        accumulate_grad_batches=t.accumulate, deterministic=config.deterministic,
        log_every_n_steps=t.log_every_n_steps, check_val_every_n_epoch=t.val_every_n_epochs,
        reload_dataloaders_every_n_epochs=1, num_sanity_val_steps=SANITY_VAL_STEPS,
        callbacks=[*checkpoints, LearningRateMonitor(logging_interval="epoch"), *callbacks],
        logger=loggers, plugins=[AtomicCheckpointIO()], enable_progress_bar=progress,
        enable_model_summary=progress, default_root_dir=run_dir)


def train(config: TrainConfig, roots: Mapping[str, Path], resume: str | None = None, *,
          progress: bool = True, callbacks: Sequence[Callback] = ()) -> TrainResult:
    """Train as ``config`` says on the datasets at ``roots`` (root name -> folder).

    ``resume``: None (fresh), ``"auto"`` (the run folder's last.ckpt if there is one) or
    a checkpoint path; a resumed run continues at the checkpoint's epoch and global step.

    Raises:
        InputError: bad datasets or an unwritable run folder (before training starts).
        TrainingError: a NaN/inf loss or a checkpoint that cannot be written; the last good
            checkpoint is kept and named in the message.
    """
    run_dir = Path(config.run_dir)
    check_writable(run_dir, "run folder")
    ckpt_path = resume_path(run_dir, resume)
    L.seed_everything(config.seed, workers=True, verbose=False)
    datamodule = TodeDataModule(config.data, roots, seed=config.seed)
    datamodule.setup("fit")
    write_text_atomic(run_dir / "config.yaml",
                      yaml.safe_dump(config_to_dict(config), sort_keys=False))
    module = build_module(config)
    if config.model.init is not None and ckpt_path is None:
        init_weights(module, config.model.init, config.model.init_partial)
    trainer = build_trainer(config, run_dir, progress=progress, callbacks=callbacks)
    if ckpt_path is not None:
        epoch, step = checkpoint_step(ckpt_path)
        print_rank_zero(f"resuming from {ckpt_path} (epoch {epoch}, global step {step})")
    last = run_dir / CHECKPOINT_DIR / f"{LAST}.ckpt"
    try:
        trainer.fit(module, datamodule=datamodule,
                    ckpt_path=str(ckpt_path) if ckpt_path is not None else None)
    except NonFiniteLossError as err:
        kept = f"the last good checkpoint is {last}" if last.is_file() else "no checkpoint yet"
        raise TrainingError(f"{err}; {kept}") from err
    best_cb = trainer.checkpoint_callback
    best_path = Path(best_cb.best_model_path) if best_cb and best_cb.best_model_path else None
    best_score = (float(best_cb.best_model_score) if best_cb and best_cb.best_model_score
                  is not None else None)
    return TrainResult(run_dir=run_dir, last_checkpoint=last, best_checkpoint=best_path,
                       best_score=best_score, monitor=config.trainer.monitor,
                       global_step=trainer.global_step,
                       epoch=trainer.current_epoch)
