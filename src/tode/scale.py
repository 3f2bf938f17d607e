"""Where the work of ``tode synth`` and ``tode complete --folder`` runs past one process:
a deterministic share of it (``--shard K/N``, for any scheduler: SLURM job arrays,
Kubernetes indexed jobs) and Ray (``--executor ray``, the ``ray`` extra: ``pip install
'tode[ray]'``) on whatever cluster :func:`connect` reaches.

Sharding a folder of captures (:func:`shard_of`): frame ``name`` belongs to share
``int(sha256(name)) % N``. The rule depends on the frame's name alone, so a frame's share
never changes when frames are added to or removed from the folder (a share by position
in the sorted list would move most frames when one is inserted), and every process
computes the same partition without talking to the others. ``tode synth --shard`` keeps
its own rule (scene index modulo N, docs/synth.md).

Ray (:func:`ray_map`): one actor per worker slot of the cluster
(:data:`CPUS_PER_WORKER` CPUs each unless told otherwise), each built once
(``setup(*setup_args)``: for ``tode complete`` the model is loaded once per actor, in the
mode the driver pinned) and fed one item at a time, so that a slow node takes fewer items;
the driver shows a progress bar and yields the results as they come.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Iterator, Sequence
from typing import Any, TypeVar

from tode.errors import InputError

#: where the work runs: this machine's processes, or Ray actors on a cluster
EXECUTORS = ("local", "ray")
LOCAL, RAY = EXECUTORS
#: what installs the Ray executor
RAY_INSTALL_HINT = "pip install 'tode[ray]'"
#: CPUs Ray reserves per actor by default: one rendering or completing process per core
CPUS_PER_WORKER = 1.0
#: hex digits of a frame name's SHA-256 that pick its share (64 bits)
SHARD_HASH_HEX_DIGITS = 16

Item = TypeVar("Item")
Result = TypeVar("Result")


def check_executor(executor: str) -> str:
    """``executor`` if it is one of :data:`EXECUTORS`, else InputError naming them."""
    if executor not in EXECUTORS:
        raise InputError(f"executor must be one of {', '.join(EXECUTORS)}, got {executor!r}")
    return executor


def shard_of(name: str, count: int) -> int:
    """The share (0 <= share < ``count``) of the frame called ``name``: the first 64 bits
    of the SHA-256 of its UTF-8 name, modulo ``count``."""
    digest = hashlib.sha256(name.encode("utf-8")).hexdigest()
    return int(digest[:SHARD_HASH_HEX_DIGITS], 16) % count


def select_shard(items: Sequence[Item], shard: tuple[int, int],
                 name: Callable[[Item], str]) -> list[Item]:
    """The items of share ``shard`` = (index, count) by their ``name`` (:func:`shard_of`),
    in their given order."""
    index, count = shard
    return [item for item in items if shard_of(name(item), count) == index]


def import_ray() -> Any:
    """The ``ray`` module, or InputError naming the extra that installs it."""
    try:
        import ray
    except ImportError:
        raise InputError(f"--executor ray needs Ray: {RAY_INSTALL_HINT}") from None
    return ray


def connect() -> Any:
    """The ``ray`` module, connected: the session this process opened already, else
    ``ray.init()``, which joins the cluster of ``$RAY_ADDRESS`` or the one ``ray start``
    started on this machine, and otherwise starts a local one on this machine's cores."""
    ray = import_ray()
    if not ray.is_initialized():
        ray.init()
    return ray


def then(init: Callable[[], object], work: Callable[[Item], Result]
         ) -> Callable[[Item], Result]:
    """A ``setup`` of :func:`ray_map` for work that needs no state: runs ``init`` once
    in the worker (e.g. one render thread), then hands each item to ``work``."""
    init()
    return work


class _Worker:
    """A Ray actor's body: ``setup(*setup_args)`` once, then the callable it returns per
    item."""

    def __init__(self, setup: Callable[..., Callable[[Any], Any]],
                 setup_args: tuple[Any, ...]) -> None:
        self.work = setup(*setup_args)

    def run(self, item: Any) -> Any:
        return self.work(item)


def ray_map(setup: Callable[..., Callable[[Item], Result]], setup_args: tuple[Any, ...],
            items: Sequence[Item], *, cpus_per_worker: float = CPUS_PER_WORKER,
            desc: str = "ray", unit: str = "item", progress: bool = True,
            total: int | None = None, weight: Callable[[Result], int] | None = None
            ) -> Iterator[Result]:
    """Run ``setup(*setup_args)(item)`` for every item on Ray actors, as many as the
    cluster has ``cpus_per_worker`` CPUs for (at most one per item), each set up once;
    yields the results in the order they finish, with a progress bar on stderr up to
    ``total`` (default one per item) that counts ``weight(result)`` per result (default
    1). An :class:`InputError` raised in a worker is
    raised here as the same one line; the actors are ended when the iteration ends."""
    import sys

    from tqdm import tqdm

    ray = connect()
    if not items:
        return
    slots = int(ray.cluster_resources().get("CPU", cpus_per_worker) // cpus_per_worker)
    actor = ray.remote(num_cpus=cpus_per_worker)(_Worker)
    workers = [actor.remote(setup, setup_args) for _ in range(max(1, min(slots, len(items))))]
    queue = list(reversed(items))
    running: dict[Any, Any] = {}
    for worker in workers:
        if queue:
            running[worker.run.remote(queue.pop())] = worker
    try:
        with tqdm(total=len(items) if total is None else total, desc=desc, unit=unit,
                  file=sys.stderr, disable=not progress, dynamic_ncols=True) as bar:
            while running:
                ready, _ = ray.wait(list(running), num_returns=1)
                worker = running.pop(ready[0])
                try:
                    result = ray.get(ready[0])
                except ray.exceptions.RayTaskError as err:
                    if isinstance(err.cause, InputError):
                        raise InputError(str(err.cause)) from None
                    raise
                if queue:
                    running[worker.run.remote(queue.pop())] = worker
                bar.update(1 if weight is None else weight(result))
                yield result
    finally:
        for worker in workers:
            ray.kill(worker)
