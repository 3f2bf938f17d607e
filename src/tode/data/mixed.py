"""Mixed training sets: several datasets concatenated, drawn with per-dataset weights."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch.utils.data import ConcatDataset, Dataset, WeightedRandomSampler


class MixedDataset(ConcatDataset):
    """Concatenation of ``datasets`` whose :meth:`sampler` draws dataset ``i`` with
    probability ``weights[i] / sum(weights)`` whatever its length (frames within a dataset
    uniformly, with replacement).

    Usage::

        mixed = MixedDataset([cleargrasp, omniverse], weights=[1, 1])
        loader = DataLoader(mixed, batch_size=16, sampler=mixed.sampler(epoch=e),
                            collate_fn=collate)

    Indexing is ConcatDataset's (``mixed[i]`` is frame i of the concatenation) and
    :meth:`set_epoch` is passed on to every dataset that has one.
    """

    def __init__(self, datasets: Sequence[Dataset], weights: Sequence[float] | None = None,
                 seed: int = 0) -> None:
        super().__init__(list(datasets))
        weights = [1.0] * len(self.datasets) if weights is None else [float(w) for w in weights]
        if len(weights) != len(self.datasets):
            raise ValueError(f"{len(self.datasets)} datasets but {len(weights)} weights")
        if any(w < 0 for w in weights) or sum(weights) <= 0:
            raise ValueError(f"weights must be non-negative with a positive sum, got {weights}")
        if any(len(d) == 0 for d in self.datasets):  # type: ignore[arg-type]
            raise ValueError("every dataset of a mixed set must hold at least one frame")
        self.weights = weights
        self.seed = int(seed)

    def frame_weights(self) -> torch.Tensor:
        """(len(self),) float64: each frame's probability of being drawn."""
        total = sum(self.weights)
        parts = [torch.full((len(d),), w / total / len(d), dtype=torch.float64)  # type: ignore[arg-type]
                 for d, w in zip(self.datasets, self.weights, strict=True)]
        return torch.cat(parts)

    def sampler(self, num_samples: int | None = None, epoch: int = 0) -> WeightedRandomSampler:
        """A sampler drawing ``num_samples`` indices (default: ``len(self)``) with
        replacement, seeded by (seed, epoch) so every run draws the same sequence."""
        generator = torch.Generator().manual_seed(self.seed * 1_000_003 + int(epoch))
        return WeightedRandomSampler(self.frame_weights(), num_samples or len(self),
                                     replacement=True, generator=generator)

    def set_epoch(self, epoch: int) -> None:
        """Pass the epoch to every dataset that takes one (seeded transforms)."""
        for dataset in self.datasets:
            if hasattr(dataset, "set_epoch"):
                dataset.set_epoch(epoch)
