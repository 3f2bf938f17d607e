"""Evaluation data under DDP: every frame scored exactly once across the processes.

Lightning gives a DDP validation loader a ``DistributedSampler``, which pads the frame
list with repeats until it divides by the number of processes, so a validation set of 5
frames on 2 processes would score frame 0 twice. :class:`UnpaddedShardSampler` shards
without padding instead; Lightning keeps it because it is a ``DistributedSampler``.

``tode eval`` under torchrun joins its process group in :func:`world_session`, which also
ends it: a barrier on success, then ``destroy_process_group`` on every process (a
process that left with the group alive could abort at exit, in gloo's teardown). Training's
process group is Lightning's.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator, Sized
from dataclasses import dataclass
from typing import Any

from torch.utils.data import DistributedSampler

from tode.errors import InputError


class UnpaddedShardSampler(DistributedSampler):
    """Process ``rank`` of ``num_replicas`` gets dataset indices ``rank, rank +
    num_replicas, rank + 2 * num_replicas, ...`` in order: over all processes every
    index once, none repeated or dropped. The processes' counts differ by at most one.

    For evaluation only: DDP keeps the processes in step during training, which needs
    equal counts. Every process must get at least one frame (the first DDP forward of an
    evaluation synchronises the model's buffers), so a dataset smaller than
    ``num_replicas`` is an InputError.
    """

    def __init__(self, dataset: Sized, num_replicas: int, rank: int) -> None:
        if len(dataset) < num_replicas:
            raise InputError(f"validation set smaller ({len(dataset)} frames) than the number "
                             f"of training processes ({num_replicas}); each process needs at "
                             "least one frame")
        super().__init__(dataset, num_replicas=num_replicas, rank=rank,  # type: ignore[arg-type]
                         shuffle=False, drop_last=False)
        self.num_samples = len(range(rank, len(dataset), num_replicas))
        self.total_size = len(dataset)

    def __iter__(self) -> Iterator[int]:
        return iter(range(self.rank, self.total_size, self.num_replicas))


@dataclass(frozen=True)
class World:
    """The processes sharing an evaluation: this one's ``rank`` of ``size``."""

    rank: int = 0
    size: int = 1

    @property
    def is_main(self) -> bool:
        """Whether this process prints and writes the outputs (rank 0)."""
        return self.rank == 0


def launched_world() -> World:
    """The process group this process was started in by ``torchrun`` (its ``RANK`` and
    ``WORLD_SIZE`` variables), joined with the gloo backend (it only gathers results, so
    it runs beside any device); ``World()`` when started alone. :func:`world_session` also
    ends the group it joins."""
    size = int(os.environ.get("WORLD_SIZE", "1"))
    if size <= 1:
        return World()
    import torch.distributed as dist

    if not dist.is_initialized():
        dist.init_process_group("gloo")
    return World(dist.get_rank(), dist.get_world_size())


@contextlib.contextmanager
def world_session() -> Iterator[World]:
    """:func:`launched_world` for the duration of a ``with`` block, then the process group
    ended, if this call started it.

    On leaving the block normally every process waits at a barrier (so no process tears
    gloo down while another still gathers) and then destroys the group; on an exception
    it destroys the group at once, without the barrier, which the processes that did not
    fail might never reach. A group that was initialised already (by a caller, or
    Lightning) is left as it is; alone (no ``WORLD_SIZE`` above 1), nothing is joined.
    """
    import torch.distributed as dist

    owned = int(os.environ.get("WORLD_SIZE", "1")) > 1 and not dist.is_initialized()
    world = launched_world()
    if not owned:
        yield world
        return
    succeeded = False
    try:
        yield world
        succeeded = True
    finally:
        try:
            if succeeded:
                dist.barrier()
        finally:
            dist.destroy_process_group()


def gather_to_main(obj: Any, world: World) -> list[Any] | None:
    """Every process's ``obj`` (picklable), in rank order, on the main process; None on
    the others. Alone: ``[obj]``."""
    if world.size == 1:
        return [obj]
    import torch.distributed as dist

    gathered: list[Any] = [None] * world.size if world.is_main else []
    dist.gather_object(obj, gathered if world.is_main else None, dst=0)
    return gathered if world.is_main else None
