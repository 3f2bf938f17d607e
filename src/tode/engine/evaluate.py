"""Evaluation of a model or a non-learned fill over a dataset: per-frame rows, the
summary (the paper's masked metrics under a named protocol) and kept frames for a report.
A network with a transparency head (``mask_head``) is also scored on its predicted mask
(IoU, F1, precision, recall: :func:`tode.metrics.mask_counts`). Used by ``tode eval`` and
``tode demo``.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from collections.abc import Callable, Collection, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.utils.data import DataLoader, Dataset, Subset
from tqdm import tqdm

from tode.data import collate
from tode.data.preprocess import limit_depth
from tode.engine.distributed import World, gather_to_main
from tode.engine.fills import fill_batch, raw_scored_mask
from tode.fileio import write_text_atomic
from tode.geometry import resize_nearest
from tode.metrics import (
    MASK_KEYS,
    MASK_THRESHOLD,
    METRIC_KEYS,
    frame_metrics,
    get_protocol,
    mask_counts,
    mask_scores,
    pooled_mask_scores,
    summarize,
)
from tode.models.common import split_output

#: column titles of the paper's table, in METRIC_KEYS order
TABLE_TITLES = ("RMSE", "REL", "MAE", "d1.05", "d1.10", "d1.25")
#: column titles of the transparency-mask table, in MASK_KEYS order
MASK_TITLES = ("IoU", "F1", "precision", "recall")
PERCENT = 100.0
UINT8_MAX = 255.0


@dataclass
class Method:
    """Something that completes depth: a name, ``predict(batch) -> (N,1,H,W)`` metres (or
    (N,2,H,W), depth and transparency logit, for a network with a mask head:
    :func:`tode.models.split_output`), and ``scored(batch) -> (N,1,H,W)`` bool, the part
    of the mask its depth is scored on (the whole mask except for the raw floor)."""

    name: str
    predict: Callable[[dict[str, Any]], torch.Tensor]
    scored: Callable[[dict[str, Any]], torch.Tensor] = lambda batch: batch["mask"]
    #: report coverage (scored / masked pixels), as the raw floor does
    reports_coverage: bool = False


def _limit(depth: torch.Tensor, depth_range: Sequence[float] | None) -> torch.Tensor:
    """Zero input depths outside [lo, hi] metres (and non-finite) by the training loaders'
    rule (:func:`tode.data.preprocess.limit_depth`); None: ``depth`` as it is (a reader
    opened with the network's preprocessing has limited it)."""
    if depth_range is None:
        return depth
    limits = (float(depth_range[0]), float(depth_range[1]))
    return torch.from_numpy(limit_depth(depth.detach().cpu().numpy(), limits))


def model_method(model: nn.Module, name: str = "model", *,
                 depth_range: Sequence[float] | None = None,
                 device: str | torch.device = "cpu") -> Method:
    """A network as a :class:`Method`; the input depth is limited to ``depth_range``
    first when one is given (None: the batches come from a reader opened with the
    network's ``preprocessing``, which has limited it, as ``tode eval`` opens it)."""
    model = model.to(device).eval()

    def predict(batch: dict[str, Any]) -> torch.Tensor:
        with torch.inference_mode():
            rgb = batch["rgb"].to(device)
            depth = _limit(batch["depth"], depth_range).to(device)
            return model(rgb, depth).float().cpu()

    return Method(name, predict)


def fill_method(fill: str, *, depth_range: Sequence[float] | None = None) -> Method:
    """A non-learned fill (``raw``, ``nearest``, ``inpaint``) as a :class:`Method`; the
    input depth is limited to ``depth_range`` first when one is given."""
    def predict(batch: dict[str, Any]) -> torch.Tensor:
        return fill_batch(fill, _limit(batch["depth"], depth_range), batch["mask"])

    if fill == "raw":
        return Method("raw", predict,
                      lambda batch: raw_scored_mask(_limit(batch["depth"], depth_range),
                                                    batch["mask"]),
                      reports_coverage=True)
    return Method(fill, predict)


@dataclass
class FrameSample:
    """One kept frame for the report: rgb (H,W,3) uint8, raw/gt/pred (H,W) metres, mask
    (H,W) bool, K (3,3) float64 pixels at this resolution; prob (H,W) float32 in [0, 1],
    the predicted probability of transparency, for a network with a mask head."""

    index: int
    frame: str
    rgb: np.ndarray
    raw: np.ndarray
    gt: np.ndarray
    mask: np.ndarray
    pred: np.ndarray
    K: np.ndarray
    prob: np.ndarray | None = None


@dataclass
class EvalResult:
    """``summary`` is :func:`tode.metrics.compute_metrics`'s dict (plus ``coverage`` in
    percent for the raw floor, and the pooled :data:`tode.metrics.MASK_KEYS` for a network
    with a mask head on a dataset with masks); ``rows`` one dict per frame (with that
    frame's mask scores); ``samples`` the kept frames."""

    method: str
    protocol: str
    summary: dict[str, float | int]
    rows: list[dict[str, Any]]
    samples: dict[int, FrameSample] = field(default_factory=dict)


def scored_pixel_counts(gt: torch.Tensor, mask: torch.Tensor, protocol: str) -> torch.Tensor:
    """(N,) pixels per frame that ``protocol`` scores: ``mask`` AND valid GT in its range,
    counted at the protocol's resolution (as :func:`tode.metrics.frame_metrics` does)."""
    proto = get_protocol(protocol)
    gt_p = resize_nearest(gt[:, 0], proto.size).double()
    mask_p = resize_nearest(mask[:, 0], proto.size).bool()
    lo, hi = proto.depth_range
    finite = torch.isfinite(gt_p)
    gt_p = torch.where(finite, gt_p, torch.zeros_like(gt_p))
    pixels = mask_p & finite & (gt_p > 0) & (gt_p >= lo) & (gt_p <= hi)
    return pixels.sum(dim=(1, 2))


def evaluate(method: Method, dataset: Dataset, protocol: str, *, batch_size: int = 4,
             workers: int = 0, keep: Collection[int] = (), progress: bool = True,
             world: World | None = None, score_masks: bool = True) -> EvalResult:
    """Score ``method`` on every frame of ``dataset`` under ``protocol`` (masked metrics).

    A method whose prediction holds a transparency logit (a network with a mask head) is
    also scored on its mask (sigmoid >= 0.5) against the dataset's, over the pixels whose
    GT the protocol scores (:func:`tode.metrics.mask_counts`): per frame in the rows, and
    pooled over every pixel of every frame in the summary.

    Args:
        method: see :func:`model_method`, :func:`fill_method`.
        dataset: items as ``tode.data.open_dataset`` gives them.
        protocol: ``transcg``, ``cleargrasp`` or ``tode`` (see tode.metrics.PROTOCOLS).
        keep: dataset indices whose arrays are kept for a report.
        score_masks: False when the dataset has no transparent masks (its masks are all
            False): the predicted mask is then only kept for the report, not scored.
        world: the processes sharing the work (:func:`tode.engine.distributed.launched_world`);
            process ``rank`` scores frames ``rank, rank + size, ...`` and the main process
            gets every frame's row once, in dataset order, so its result equals a single
            process's exactly. The other processes return their own share only.

    Returns:
        The summary, per-frame rows and kept samples.
    """
    get_protocol(protocol)
    world = world or World()
    indices = list(range(world.rank, len(dataset), world.size))  # type: ignore[arg-type]
    loader = DataLoader(Subset(dataset, indices), batch_size=batch_size, num_workers=workers,
                        collate_fn=collate, shuffle=False)
    keep = set(keep)
    rows: list[dict[str, Any]] = []
    values_all: list[torch.Tensor] = []
    nonempty_all: list[torch.Tensor] = []
    samples: dict[int, FrameSample] = {}
    counts_all: list[torch.Tensor] = []
    masked_total = scored_total = 0
    bar = tqdm(loader, desc=f"eval {method.name}", unit="batch",
               disable=not (progress and world.is_main))
    for batch in bar:
        pred, logit = split_output(method.predict(batch))
        gt, mask = batch["depth_gt"], batch["mask"].bool()
        counts = (mask_counts(logit, mask, gt, protocol)
                  if logit is not None and score_masks else None)
        frame_scores = None if counts is None else mask_scores(counts)
        if counts is not None:
            counts_all.append(counts)
        scored = method.scored(batch).bool() & mask
        values, nonempty = frame_metrics(pred, gt, scored, protocol)
        values_all.append(values)
        nonempty_all.append(nonempty)
        masked = scored_pixel_counts(gt, mask, protocol)
        scored_n = scored_pixel_counts(gt, scored, protocol)
        masked_total += int(masked.sum())
        scored_total += int(scored_n.sum())
        for i, meta in enumerate(batch["meta"]):
            index = indices[len(rows)]
            row: dict[str, Any] = {"index": index, "frame": meta.get("frame", ""),
                                   "source": meta.get("source", ""),
                                   "pixels": int(scored_n[i]), "empty": not bool(nonempty[i])}
            row.update({key: float(values[i, k]) for k, key in enumerate(METRIC_KEYS)})
            if method.reports_coverage:
                row["coverage"] = (PERCENT * int(scored_n[i]) / int(masked[i])
                                   if int(masked[i]) else math.nan)
            if frame_scores is not None:
                row.update({key: float(frame_scores[i, k]) for k, key in enumerate(MASK_KEYS)})
            rows.append(row)
            if index in keep:
                samples[index] = FrameSample(
                    index=index, frame=str(row["frame"]),
                    rgb=np.round(batch["rgb"][i].permute(1, 2, 0).numpy() * UINT8_MAX
                                 ).astype(np.uint8),
                    raw=batch["depth"][i, 0].numpy(), gt=gt[i, 0].numpy(),
                    mask=mask[i, 0].numpy(), pred=pred[i, 0].numpy(),
                    K=batch["K"][i].double().numpy(),
                    prob=None if logit is None else torch.sigmoid(logit[i, 0]).numpy())
    empty_values = torch.zeros(0, len(METRIC_KEYS), dtype=torch.float64)
    share = (rows, torch.cat(values_all) if values_all else empty_values,
             torch.cat(nonempty_all) if nonempty_all else torch.zeros(0, dtype=torch.bool),
             samples, masked_total, scored_total,
             torch.cat(counts_all) if counts_all else None)
    shares = gather_to_main(share, world)
    if shares is not None:  # the main process: every frame, in dataset order
        gathered = [row for s in shares for row in s[0]]
        order = np.argsort([row["index"] for row in gathered], kind="stable")
        rows = [gathered[i] for i in order]
        values_t = torch.cat([s[1] for s in shares])[torch.from_numpy(order)]
        nonempty_t = torch.cat([s[2] for s in shares])[torch.from_numpy(order)]
        samples = {k: v for s in shares for k, v in s[3].items()}
        masked_total, scored_total = sum(s[4] for s in shares), sum(s[5] for s in shares)
        mask_shares = [s[6] for s in shares if s[6] is not None]
        counts_t = torch.cat(mask_shares) if mask_shares else None
    else:
        values_t, nonempty_t, counts_t = share[1], share[2], share[6]
    summary = summarize(values_t, nonempty_t, protocol)
    if method.reports_coverage:
        summary["coverage"] = PERCENT * scored_total / masked_total if masked_total else math.nan
    if counts_t is not None:
        summary.update(pooled_mask_scores(counts_t))
    return EvalResult(method.name, protocol, summary, rows, samples)


def format_table(summaries: Mapping[str, Mapping[str, float | int]], protocol: str) -> str:
    """The paper's table (masked RMSE, REL, MAE in metres and d1.05/1.10/1.25 in percent)
    for several methods, headed by the protocol; frame and empty-frame counts per row."""
    proto = get_protocol(protocol)
    lo, hi = proto.depth_range
    header = (f"Masked metrics, protocol {proto.name} ({proto.source}): computed at "
              f"{proto.size[0]}x{proto.size[1]} (nearest), GT in [{lo:g}, {hi:g}] m; "
              "RMSE/MAE in m, REL a fraction, deltas in %")
    width = max([len("method"), *(len(n) for n in summaries)])
    lines = [header, f"{'method':<{width}}  " + "  ".join(f"{t:>7}" for t in TABLE_TITLES)
             + f"  {'frames':>6}  {'empty':>5}  note"]
    for name, s in summaries.items():
        cells = [f"{s[k]:>7.4f}" if k in ("rmse", "rel", "mae") else f"{s[k]:>7.2f}"
                 for k in METRIC_KEYS]
        note = (f"scored where raw depth exists: coverage {s['coverage']:.1f}% of masked "
                "pixels" if "coverage" in s else "")
        lines.append(f"{name:<{width}}  " + "  ".join(cells)
                     + f"  {int(s['frames']):>6}  {int(s['empty_frames']):>5}  {note}".rstrip())
    masks = {name: s for name, s in summaries.items() if MASK_KEYS[0] in s}
    if masks:
        lines += ["", mask_table_header(protocol),
                  f"{'method':<{width}}  " + "  ".join(f"{t:>9}" for t in MASK_TITLES)]
        lines += [f"{name:<{width}}  " + "  ".join(f"{s[k]:>9.4f}" for k in MASK_KEYS)
                  for name, s in masks.items()]
    return "\n".join(lines)


def mask_table_header(protocol: str) -> str:
    """What the transparency-mask scores are, for the tables of :func:`format_table` and
    the report."""
    proto = get_protocol(protocol)
    return (f"Transparency mask (sigmoid of the logit >= {MASK_THRESHOLD:g}) against the "
            f"dataset's, pooled over the pixels of every frame whose GT protocol {proto.name} "
            f"scores, at {proto.size[0]}x{proto.size[1]} (nearest); fractions")


def write_metrics_json(path: str | os.PathLike[str], protocol: str,
                       summaries: Mapping[str, Mapping[str, float | int]],
                       extra: Mapping[str, Any] | None = None) -> None:
    """``{"protocol": ..., "methods": {name: summary}, **extra}`` as JSON, atomically
    (NaN is written as null)."""
    def clean(value: Any) -> Any:
        if isinstance(value, float) and not math.isfinite(value):
            return None
        if isinstance(value, dict):
            return {k: clean(v) for k, v in value.items()}
        return value

    doc = {"protocol": protocol, "methods": clean(dict(summaries)), **clean(dict(extra or {}))}
    write_text_atomic(path, json.dumps(doc, indent=2) + "\n")


def write_frames_csv(path: str | os.PathLike[str], results: Sequence[EvalResult]) -> None:
    """One row per (method, frame): index, frame, source, pixels, empty, the six metrics
    and coverage (raw floor only), and the four mask scores when a method has them (a
    network with a mask head); written atomically."""
    columns = ["method", "index", "frame", "source", "pixels", "empty", *METRIC_KEYS,
               "coverage"]
    if any(MASK_KEYS[0] in row for result in results for row in result.rows):
        columns += MASK_KEYS
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=columns, restval="", lineterminator="\n")
    writer.writeheader()
    for result in results:
        for row in result.rows:
            writer.writerow({"method": result.method, **row})
    write_text_atomic(path, buffer.getvalue())
