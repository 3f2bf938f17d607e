"""Training speed on the CPU: images per second at 320x240, batch 4, through Lightning
(our TodeModule in a Trainer, as ``tode train`` runs it) and through a plain PyTorch loop
over the same model, loss and optimizer, on the same in-memory batches. The difference is
what the engine costs.

Replaces this benchmark's section of BENCHMARKS.md (``--no-write`` to skip).

Run: ``.venv/bin/python benchmarks/train_speed.py [--steps 4] [--warmup 1] [--model tode]``
"""

from __future__ import annotations

import argparse
import statistics
import time
from typing import Any

import lightning as L
import torch
from bench_report import command_line, machine_line, update_section
from torch.utils.data import DataLoader, Dataset

from tode.engine.module import TodeModule

SIZE = (320, 240)
BATCH = 4
DISTINCT_BATCHES = 2
FOCAL_PX = 300.0


class Frames(Dataset):
    """``DISTINCT_BATCHES x BATCH`` random frames (rgb, depth, GT, mask, K), in memory."""

    def __init__(self, count: int) -> None:
        width, height = SIZE
        g = torch.Generator().manual_seed(0)
        self.rgb = torch.rand(count, 3, height, width, generator=g)
        self.gt = 0.5 + torch.rand(count, 1, height, width, generator=g)
        self.mask = torch.rand(count, 1, height, width, generator=g) > 0.7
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


def _module(model: str) -> TodeModule:
    torch.manual_seed(0)
    return TodeModule(model={"name": model}, data_info={"size": list(SIZE),
                                                         "depth_range": [0.3, 1.5]},
                      loss={"depth_loss": "l1", "beta": 0.1},
                      optim={"lr": 1e-3, "weight_decay": 0.05},
                      schedule={"milestones": [20, 30, 35], "gamma": 0.1})


def _loader(steps: int) -> DataLoader:
    data = Frames(DISTINCT_BATCHES * BATCH)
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


def lightning_seconds(model: str, steps: int) -> list[float]:
    """Seconds per optimizer step (forward, loss, backward, AdamW) in a Lightning Trainer."""
    timer = _StepTimer()
    trainer = L.Trainer(accelerator="cpu", devices=1, max_steps=steps, logger=False,
                        enable_checkpointing=False, enable_progress_bar=False,
                        enable_model_summary=False, num_sanity_val_steps=0,
                        callbacks=[timer], limit_val_batches=0)
    trainer.fit(_module(model), train_dataloaders=_loader(steps))
    return timer.times


def plain_seconds(model: str, steps: int) -> list[float]:
    """The same step in a hand-written loop."""
    module = _module(model)
    net, loss_fn = module.model.train(), module.loss_fn
    optimizer = module.configure_optimizers()["optimizer"]
    times = []
    for batch in _loader(steps):
        start = time.perf_counter()
        loss = loss_fn(net(batch["rgb"], batch["depth"]), batch["depth_gt"], batch["mask"],
                       batch["K"])["loss"]
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        times.append(time.perf_counter() - start)
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=4, help="timed steps per engine")
    parser.add_argument("--warmup", type=int, default=1, help="untimed first steps")
    parser.add_argument("--model", default="tode")
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args()
    total = args.steps + args.warmup
    rows = []
    for name, run in (("plain PyTorch loop", plain_seconds), ("Lightning (tode train)",
                                                              lightning_seconds)):
        times = run(args.model, total)[args.warmup:]
        median = statistics.median(times)
        rows.append((name, median, BATCH / median))
        print(f"{name}: {median:.2f} s/step, {BATCH / median:.2f} images/s")
    overhead = 100.0 * (rows[1][1] / rows[0][1] - 1.0)
    body = "\n".join([
        f"## Training speed (CPU, {args.model}, {SIZE[0]}x{SIZE[1]}, batch {BATCH})", "",
        f"`{command_line()}` - {machine_line()}. Median of {args.steps} steps after "
        f"{args.warmup} warm-up; one step = forward, TODE loss, backward, AdamW.", "",
        "| loop | s / step | images / s |", "|---|---|---|",
        *[f"| {n} | {s:.2f} | {ips:.2f} |" for n, s, ips in rows], "",
        f"Lightning costs {overhead:+.1f}% per step over the plain loop on this machine "
        "(differences of a few percent are within the noise of a shared CPU)."])
    if not args.no_write:
        update_section("train_speed", body)
    print(body)


if __name__ == "__main__":
    main()
