"""``tode data check``: read every frame of a dataset and report what is there and wrong."""

from __future__ import annotations

from collections import Counter, defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tode.cli_args import parse_dataset_spec
from tode.data.kinds import get_kind
from tode.errors import InputError

#: how the positional argument is named in errors
SPEC_ARGUMENT = "dataset"
#: decimals K is rounded to when grouping frames by intrinsics
K_DECIMALS = 3


def splits_to_check(kind: str, root: Path, split: str | None) -> list[str | None]:
    """The given split, else every split the kind has at ``root`` ([None]: no splits)."""
    if split is not None:
        return [split]
    splits = get_kind(kind).splits_at(root)
    return [None] if splits is None else list(splits)


@dataclass
class CheckReport:
    """What ``tode data check`` found; :meth:`format` renders it, :attr:`clean` decides
    the exit code."""

    spec: str
    counts: dict[str, Counter] = field(default_factory=dict)
    problems: list[str] = field(default_factory=list)
    frames_read: int = 0
    raw_valid: list[float] = field(default_factory=list)
    gt_valid: list[float] = field(default_factory=list)
    raw_medians: list[float] = field(default_factory=list)
    gt_min: float = float("inf")
    gt_max: float = 0.0
    gt_medians: list[float] = field(default_factory=list)
    mask_fraction: list[float] = field(default_factory=list)
    empty_masks: int = 0
    intrinsics: dict[tuple[str, int, int, tuple[float, ...]], int] = field(
        default_factory=lambda: defaultdict(int))

    @property
    def clean(self) -> bool:
        """True when frames were found and every one of them read without a problem."""
        return not self.problems and self.frames_read > 0

    def add(self, item: dict[str, Any]) -> None:
        """Accumulate one item's statistics (native resolution)."""
        depth = item["depth"][0].numpy()
        gt = item["depth_gt"][0].numpy()
        mask = item["mask"][0].numpy()
        self.frames_read += 1
        self.raw_valid.append(float((depth > 0).mean()))
        self.gt_valid.append(float((gt > 0).mean()))
        if (depth > 0).any():
            self.raw_medians.append(float(np.median(depth[depth > 0])))
        if (gt > 0).any():
            valid = gt[gt > 0]
            self.gt_min = min(self.gt_min, float(valid.min()))
            self.gt_max = max(self.gt_max, float(valid.max()))
            self.gt_medians.append(float(np.median(valid)))
        self.mask_fraction.append(float(mask.mean()))
        self.empty_masks += int(not mask.any())
        K = item["K"].double().numpy()
        key = (item["meta"]["camera"], int(depth.shape[1]), int(depth.shape[0]),
               tuple(np.round([K[0, 0], K[1, 1], K[0, 2], K[1, 2]], K_DECIMALS).tolist()))
        self.intrinsics[key] += 1

    def format(self) -> str:
        """The human-readable report."""
        lines = [f"tode data check {self.spec}"]
        for split, counter in self.counts.items():
            per_camera = ", ".join(f"{cam} {n}" for cam, n in sorted(counter.items()))
            lines.append(f"split {split}: {sum(counter.values())} frames ({per_camera})")
        lines.append(f"frames read: {self.frames_read}, problems: {len(self.problems)}")
        lines += [f"  {problem}" for problem in self.problems]
        if self.frames_read:
            lines.append(f"raw depth: {100 * np.mean(self.raw_valid):.1f}% of pixels valid; "
                         f"median of frame medians {_median(self.raw_medians)}")
            gt_range = (f"{self.gt_min:.3f}-{self.gt_max:.3f} m" if self.gt_medians
                        else "none")
            lines.append(f"GT depth: {100 * np.mean(self.gt_valid):.1f}% of pixels valid; "
                         f"range {gt_range}; median of frame medians "
                         f"{_median(self.gt_medians)}")
            lines.append(f"mask: {100 * np.mean(self.mask_fraction):.1f}% of pixels on "
                         f"average; {self.empty_masks} frame(s) with an empty mask")
            lines.append("intrinsics (as stored):")
            for (camera, width, height, (fx, fy, cx, cy)), n in sorted(self.intrinsics.items()):
                lines.append(f"  {camera} {width}x{height}: fx {fx:g} fy {fy:g} cx {cx:g} "
                             f"cy {cy:g} ({n} frames)")
        lines.append(f"result: {'clean' if self.clean else 'PROBLEMS FOUND'}")
        return "\n".join(lines)


def _median(values: list[float]) -> str:
    return f"{np.median(values):.3f} m" if values else "none"


def check_dataset(spec: str, options: dict[str, Any] | None = None, limit: int | None = None,
                  progress: bool = True) -> CheckReport:
    """Open ``spec`` (``KIND:ROOT[:SPLIT]``) split by split, read every frame (or the first
    ``limit`` of each split) at its stored size, and gather counts, problems and
    statistics. A frame met in several splits is read once."""
    from tqdm import tqdm

    from tode.data import open_dataset

    kind, root, split = parse_dataset_spec(spec, SPEC_ARGUMENT)
    report = CheckReport(spec)
    if not root.is_dir() or next(root.iterdir(), None) is None:
        report.problems.append(f"{root}: dataset root is missing or empty")
        return report
    seen: set[str] = set()
    try:
        splits = splits_to_check(kind, root, split)
    except InputError as err:
        report.problems.append(str(err))
        return report
    for name in splits:
        label = name or "all"
        try:
            dataset = open_dataset(kind, root, name, **(options or {}))
        except InputError as err:
            report.problems.append(str(err))
            continue
        report.counts[label] = Counter(ref.camera for ref in dataset.frames)
        count = len(dataset) if limit is None else min(limit, len(dataset))
        for index in tqdm(range(count), desc=f"checking {label}", disable=not progress,
                          unit="frame"):
            source = dataset.frames[index].source
            if source in seen:
                continue
            seen.add(source)
            try:
                report.add(dataset.load(index))
            except InputError as err:
                report.problems.append(str(err))
    return report
