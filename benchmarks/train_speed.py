"""Training speed on the CPU: seconds per optimizer step at 320x240, batch 4, through
Lightning (our TodeModule in a Trainer, as ``tode train`` runs it) and through a plain
PyTorch loop over the same model, loss and optimizer, on the same in-memory batches. The
difference is what the engine costs.

The two loops run in interleaved rounds (the order alternates round by round), so drifts
of a shared machine's speed fall on both; each round's first steps are untimed warm-up.
The section reports each loop's median step and the per-round ratio's median and range:
a range that holds 1.0 means no difference was resolved. The defaults run 24 steps, two
to three minutes at 5-6 s per step (2 cores).

Replaces this benchmark's section of BENCHMARKS.md (``--no-write`` to skip).

Run: ``.venv/bin/python benchmarks/train_speed.py [--rounds 4] [--steps 2] [--warmup 1]
[--model tode] [--size 320x240]``
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable
from typing import Any

import lightning as L
import torch
from bench_report import command_line, machine_line, update_section
from torch.utils.data import DataLoader, Dataset

from tode.cli_args import parse_size
from tode.engine.module import TodeModule

DEFAULT_SIZE = "320x240"
BATCH = 4
DISTINCT_BATCHES = 2
FOCAL_PX = 300.0
#: share of each random frame's pixels in its transparent mask (their raw depth is 0)
MASKED_FRACTION = 0.3


class Frames(Dataset):
    """``DISTINCT_BATCHES x BATCH`` random frames (rgb, depth, GT, mask, K), in memory."""

    def __init__(self, count: int, size: tuple[int, int]) -> None:
        width, height = size
        g = torch.Generator().manual_seed(0)
        self.rgb = torch.rand(count, 3, height, width, generator=g)
        self.gt = 0.5 + torch.rand(count, 1, height, width, generator=g)
        self.mask = torch.rand(count, 1, height, width, generator=g) < MASKED_FRACTION
        self.depth = torch.where(self.mask, torch.zeros_like(self.gt), self.gt)
        self.K = torch.tensor([[FOCAL_PX, 0, width / 2], [0, FOCAL_PX, height / 2], [0, 0, 1]])

    def __len__(self) -> int:
        return len(self.rgb)

    def __getitem__(self, i: int) -> dict[str, Any]:
        return {"rgb": self.rgb[i], "depth": self.depth[i], "depth_gt": self.gt[i],
                "mask": self.mask[i], "K": self.K, "meta": {"source": f"random/{i}"}}


def _collate(items: list[dict[str, Any]]) -> dict[str, Any]:
    batch = {k: torch.stack([it[k] for it in items]) for k in items[0] if k != "meta"}
    batch["meta"] = [it["meta"] for it in items]
    return batch


def _module(model: str, size: tuple[int, int]) -> TodeModule:
    torch.manual_seed(0)
    return TodeModule(model={"name": model},
                      preprocessing={"size": list(size), "depth_range": [0.3, 1.5]},
                      loss={"depth_loss": "l1", "beta": 0.1},
                      optim={"lr": 1e-3, "weight_decay": 0.05},
                      schedule={"milestones": [20, 30, 35], "gamma": 0.1})


def _loader(steps: int, size: tuple[int, int]) -> DataLoader:
    data = Frames(DISTINCT_BATCHES * BATCH, size)
    # the same few batches repeated: the data path is not what is measured here
    indices = [i % len(data) for i in range(steps * BATCH)]
    return DataLoader(torch.utils.data.Subset(data, indices), batch_size=BATCH,
                      collate_fn=_collate)


class _StepTimer(L.Callback):
    def __init__(self) -> None:
        self.times: list[float] = []
        self._start = 0.0

    def on_train_batch_start(self, *args: Any) -> None:
        self._start = time.perf_counter()

    def on_train_batch_end(self, *args: Any) -> None:
        self.times.append(time.perf_counter() - self._start)


#: (model name, (width, height), steps) -> seconds of each step
Loop = Callable[[str, tuple[int, int], int], list[float]]


def lightning_seconds(model: str, size: tuple[int, int], steps: int) -> list[float]:
    """Seconds of each optimizer step (forward, loss, backward, AdamW) in a Lightning
    Trainer."""
    timer = _StepTimer()
    trainer = L.Trainer(accelerator="cpu", devices=1, max_steps=steps, logger=False,
                        enable_checkpointing=False, enable_progress_bar=False,
                        enable_model_summary=False, num_sanity_val_steps=0,
                        callbacks=[timer], limit_val_batches=0)
    trainer.fit(_module(model, size), train_dataloaders=_loader(steps, size))
    return timer.times


def plain_seconds(model: str, size: tuple[int, int], steps: int) -> list[float]:
    """Seconds of each of the same steps in a hand-written loop."""
    module = _module(model, size)
    net, loss_fn = module.model.train(), module.loss_fn
    optimizer = module.configure_optimizers()["optimizer"]
    times = []
    for batch in _loader(steps, size):
        start = time.perf_counter()
        loss = loss_fn(net(batch["rgb"], batch["depth"]), batch["depth_gt"], batch["mask"],
                       batch["K"])["loss"]
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        times.append(time.perf_counter() - start)
    return times


LOOPS: dict[str, Loop] = {"plain PyTorch loop": plain_seconds,
                          "Lightning (tode train)": lightning_seconds}
PLAIN, LIGHTNING = LOOPS


def interleaved(model: str, size: tuple[int, int], rounds: int, steps: int,
                warmup: int) -> dict[str, list[list[float]]]:
    """Loop name -> per round, the seconds of its ``steps`` timed steps; the loops take
    turns, the first one alternating, and each round starts with ``warmup`` untimed
    steps."""
    names = list(LOOPS)
    times: dict[str, list[list[float]]] = {name: [] for name in names}
    for round_ in range(rounds):
        for name in names if round_ % 2 == 0 else names[::-1]:
            times[name].append(LOOPS[name](model, size, warmup + steps)[warmup:])
            print(f"round {round_ + 1}/{rounds}, {name}: "
                  f"{statistics.median(times[name][-1]):.2f} s/step", flush=True)
    return times


def report(model: str, size: tuple[int, int], times: dict[str, list[list[float]]],
           steps: int, warmup: int) -> str:
    """The BENCHMARKS.md section: each loop's median and range of step seconds, and the
    Lightning / plain ratio of per-round medians (median and range over rounds)."""
    rows = []
    for name, per_round in times.items():
        flat = [t for block in per_round for t in block]
        median = statistics.median(flat)
        rows.append(f"| {name} | {median:.2f} | {min(flat):.2f} - {max(flat):.2f} | "
                    f"{BATCH / median:.2f} |")
    ratios = [statistics.median(lit) / statistics.median(plain)
              for plain, lit in zip(times[PLAIN], times[LIGHTNING], strict=True)]
    low, high = min(ratios), max(ratios)
    verdict = ("no difference is resolved (the range holds 1.0)" if low <= 1.0 <= high
               else f"Lightning is {'slower' if low > 1.0 else 'faster'} in every round")
    return "\n".join([
        f"## Training speed (CPU, {model}, {size[0]}x{size[1]}, batch {BATCH})", "",
        f"`{command_line()}` - {machine_line()}. {len(ratios)} interleaved rounds of "
        f"{steps} timed steps per loop after {warmup} warm-up; one step = forward, TODE "
        "loss, backward, AdamW.", "",
        "| loop | median s / step | range s / step | images / s |", "|---|---|---|---|",
        *rows, "",
        f"Lightning / plain, per-round median step: median {statistics.median(ratios):.3f}, "
        f"range {low:.3f} - {high:.3f} over {len(ratios)} rounds: {verdict}."])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=4, help="interleaved rounds")
    parser.add_argument("--steps", type=int, default=2, help="timed steps per loop per round")
    parser.add_argument("--warmup", type=int, default=1, help="untimed steps per round")
    parser.add_argument("--model", default="tode")
    parser.add_argument("--size", default=DEFAULT_SIZE, help="WxH, pixels")
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args()
    if args.rounds < 1 or args.steps < 1 or args.warmup < 0:
        parser.error("--rounds and --steps must be >= 1, --warmup >= 0")
    size = parse_size(args.size)
    times = interleaved(args.model, size, args.rounds, args.steps, args.warmup)
    body = report(args.model, size, times, args.steps, args.warmup)
    if not args.no_write:
        update_section("train_speed", body)
    print(body)


if __name__ == "__main__":
    main()
