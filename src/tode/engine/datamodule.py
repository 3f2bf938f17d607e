"""The Lightning DataModule: config datasets -> DataLoaders (mixing, augmentation, workers)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path

import lightning as L
import numpy as np
import torch
from torch.utils.data import ConcatDataset, DataLoader, Dataset, RandomSampler, Subset

from tode.data import MixedDataset, collate, open_dataset
from tode.data.transforms import RandomZoom, default_train_transform
from tode.engine.config import DataConfig, DatasetConfig
from tode.engine.distributed import UnpaddedShardSampler
from tode.errors import InputError

#: mixes the run seed and the epoch into one sampler seed
EPOCH_SEED_STRIDE = 1_000_003


def open_configured(ds: DatasetConfig, roots: Mapping[str, Path], data: DataConfig,
                    train: bool, seed: int) -> Dataset:
    """Open one config dataset with the config's preprocessing (size, depth range and colour
    resizing; input and GT range-limited alike); the training sets get the default
    augmentation when ``data.augment`` (with the depth augmentation when
    ``data.depth_augmentation``, and a :class:`~tode.data.transforms.RandomZoom` of each
    decoded frame when ``data.zoom`` > 0). ``max_frames`` keeps that many evenly spaced frames."""
    transform = (default_train_transform(seed=seed, depth_augmentation=data.depth_augmentation,
                                         photometric=data.photometric,
                                         colour_dropout=data.colour_dropout,
                                         aspect_squash=data.aspect_squash,
                                         colour_shift=data.colour_shift,
                                         failure_swap=data.failure_swap,
                                         depth_dropout=data.depth_dropout)
                 if (train and data.augment) else None)
    zoom = RandomZoom(data.zoom, seed=seed) if (train and data.augment and data.zoom > 0) else None
    try:
        dataset: Dataset = open_dataset(
            ds.kind, roots[ds.root], ds.split, preprocessing=data.preprocessing,
            transform=transform, raw_transform=zoom, on_error=data.on_error, **ds.options)
    except InputError as err:
        raise InputError(f"dataset {ds.kind}:{ds.root}{':' + ds.split if ds.split else ''}: "
                         f"{err}") from err
    if ds.max_frames is not None and ds.max_frames < len(dataset):
        keep = np.linspace(0, len(dataset) - 1, ds.max_frames).round().astype(int)
        dataset = _EpochSubset(dataset, sorted(set(keep.tolist())))
    return dataset


class _EpochSubset(Subset):
    """A Subset that passes :meth:`set_epoch` on to its dataset."""

    def set_epoch(self, epoch: int) -> None:
        if hasattr(self.dataset, "set_epoch"):
            self.dataset.set_epoch(epoch)


class TodeDataModule(L.LightningDataModule):
    """Training and validation data from a :class:`DataConfig`.

    Several training datasets are drawn through :class:`~tode.data.MixedDataset` with
    their ``weight``; one is shuffled. Either way the order is seeded by (seed, epoch), and
    the loaders are rebuilt every epoch (the Trainer's ``reload_dataloaders_every_n_epochs
    = 1``) so the augmentation and order of epoch ``e`` are the same after a resume.
    Validation datasets are concatenated and scored together.
    """

    def __init__(self, data: DataConfig, roots: Mapping[str, Path], seed: int = 0) -> None:
        super().__init__()
        if not data.train:
            raise InputError("config key 'data.train': no training dataset given")
        if not data.val:
            raise InputError("config key 'data.val': no validation dataset given")
        self.data = data
        self.roots = dict(roots)
        self.seed = seed
        self.train_set: Dataset | None = None
        self.val_set: Dataset | None = None

    def setup(self, stage: str | None = None) -> None:
        """Open the datasets (every file list is read here, before training starts)."""
        if self.train_set is None:
            parts = [open_configured(ds, self.roots, self.data, True, self.seed)
                     for ds in self.data.train]
            self.train_set = (parts[0] if len(parts) == 1 else MixedDataset(
                parts, [ds.weight for ds in self.data.train], seed=self.seed))
        if self.val_set is None:
            parts = [open_configured(ds, self.roots, self.data, False, self.seed)
                     for ds in self.data.val]
            self.val_set = parts[0] if len(parts) == 1 else ConcatDataset(parts)

    def _loader(self, dataset: Dataset, batch_size: int, **kwargs: object) -> DataLoader:
        return DataLoader(dataset, batch_size=batch_size, num_workers=self.data.workers,
                          collate_fn=collate, pin_memory=torch.cuda.is_available(), **kwargs)

    def train_dataloader(self) -> DataLoader:
        epoch = self.trainer.current_epoch if self.trainer is not None else 0
        dataset = self.train_set
        assert dataset is not None, "setup() was not called"
        if hasattr(dataset, "set_epoch"):
            dataset.set_epoch(epoch)
        if isinstance(dataset, MixedDataset):
            sampler = dataset.sampler(epoch=epoch)
        else:
            generator = torch.Generator().manual_seed(self.seed * EPOCH_SEED_STRIDE + epoch)
            sampler = RandomSampler(dataset, generator=generator)
        # a partial last batch is dropped unless it would be every batch of a process:
        # under DDP each process draws ceil(frames / processes) of the frames
        processes = self.trainer.world_size if self.trainer is not None else 1
        share = math.ceil(len(dataset) / processes)  # type: ignore[arg-type]
        return self._loader(dataset, self.data.batch_size, sampler=sampler,
                            drop_last=share >= self.data.batch_size)

    def val_dataloader(self) -> DataLoader:
        assert self.val_set is not None, "setup() was not called"
        batch_size = self.data.val_batch_size or self.data.batch_size
        if self.trainer is None or self.trainer.world_size == 1:
            return self._loader(self.val_set, batch_size, shuffle=False)
        # under DDP each process scores its own frames, none twice (Lightning's sampler pads)
        sampler = UnpaddedShardSampler(self.val_set, self.trainer.world_size,  # type: ignore[arg-type]
                                       self.trainer.global_rank)
        return self._loader(self.val_set, batch_size, sampler=sampler)
