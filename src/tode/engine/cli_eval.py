"""``tode eval --checkpoint C | --fill raw|nearest|inpaint --dataset KIND:ROOT[:SPLIT]
--protocol transcg|cleargrasp|tode [--out DIR] [--report]``: the paper's table (and, for a
network with a transparency head, its mask's IoU, F1, precision and recall)."""

from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import TYPE_CHECKING

from tode.cli_args import (
    EXIT_OK,
    add_alias,
    add_dataset_argument,
    add_dataset_option_argument,
    add_no_progress_argument,
    add_size_argument,
    parse_dataset_options,
    parse_dataset_spec,
    parse_size,
)
from tode.errors import InputError
from tode.models.heads import has_mask_head
from tode.names import FILLS, MASK_POLICY_OBJECTS, MASK_POLICY_REFERENCE
from tode.pretrained import checkpoint_path, list_pretrained
from tode.protocols import PROTOCOLS, get_protocol

if TYPE_CHECKING:
    from tode.engine.distributed import World
    from tode.protocols import Protocol

DEFAULT_REPORT_FRAMES = 12


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``tode eval``."""
    parser = argparse.ArgumentParser(
        prog="tode eval", description="Evaluate a checkpoint or a non-learned fill on a "
        "dataset: the paper's masked metrics under a named protocol (docs/evaluation.md).")
    what = parser.add_mutually_exclusive_group(required=True)
    what.add_argument("--checkpoint", help="our .ckpt or .safetensors, the authors' .tar, or "
                      f"a bundled model's name ({', '.join(list_pretrained())})")
    fill = what.add_argument("--fill", choices=FILLS,
                             help="a non-learned fill (a floor) instead of a checkpoint")
    add_alias(what, "--model", fill)
    add_dataset_argument(parser, "the dataset to evaluate")
    add_dataset_option_argument(parser)
    parser.add_argument("--protocol", required=True, choices=tuple(PROTOCOLS))
    add_size_argument(parser, "input size (default: a checkpoint's recorded size, a fill's "
                      "the protocol's)")
    parser.add_argument("--out", help="folder for metrics.json, frames.csv (and the report)")
    parser.add_argument("--report", action="store_true", help="also write report.html")
    parser.add_argument("--report-frames", type=int, default=DEFAULT_REPORT_FRAMES,
                        help="frames shown in the report (evenly spaced)")
    parser.add_argument("--batch-size", type=int, default=4)
    parser.add_argument("--workers", type=int, default=0)
    parser.add_argument("--device", default="cpu")
    add_no_progress_argument(parser)
    return parser


def main(argv: list[str]) -> int:
    """Entry point of ``tode eval``; returns the exit code."""
    args = build_parser().parse_args(argv)
    if args.report and not args.out:
        raise InputError("--report needs --out DIR")
    if args.report_frames < 0 or args.batch_size < 1:
        raise InputError("--report-frames must be >= 0 and --batch-size >= 1")
    protocol = get_protocol(args.protocol)
    from tode.engine.distributed import world_session

    # under torchrun: the process group, joined here, ends when every process is done
    with world_session() as world:
        return _evaluate(args, protocol, world)


def _evaluate(args: argparse.Namespace, protocol: Protocol, world: World) -> int:
    """``tode eval`` with its parsed arguments, as process ``world.rank`` of ``world.size``
    (the main one prints and writes); returns the exit code."""
    from dataclasses import replace

    from tode.data import open_dataset
    from tode.data.preprocess import Preprocessing
    from tode.engine.evaluate import (
        evaluate,
        fill_method,
        format_table,
        model_method,
        write_frames_csv,
        write_metrics_json,
    )
    device = args.device
    if device == "cuda" and world.size > 1:  # one GPU per process under torchrun
        device = f"cuda:{os.environ.get('LOCAL_RANK', '0')}"
    kind, root, split = parse_dataset_spec(args.dataset)
    mask_head = False
    if args.checkpoint:
        from tode.models import load_checkpoint

        model = load_checkpoint(checkpoint_path(args.checkpoint), device)
        # the network's own (the authors' .tar and its converted copy: their bilinear
        # colour at 320x240, [0, 10] m)
        preprocessing = model.preprocessing
        name = Path(args.checkpoint).stem
        mask_head = has_mask_head(model)
        method = model_method(model, name, device=device)
        described = (f"checkpoint {args.checkpoint} ({model.checkpoint_info['format']}, "
                     f"model {model.model_config.get('name')})")
    else:  # a fill has no preprocessing of its own: the protocol's size and range
        preprocessing = Preprocessing(size=protocol.size, depth_range=protocol.depth_range)
        method = fill_method(args.fill)
        described = f"non-learned fill {args.fill!r}"
    if args.size:
        preprocessing = replace(preprocessing, size=parse_size(args.size))
    # the reader limits the input depth (once); GT is not range-limited: the protocol
    # decides which GT pixels count
    dataset = open_dataset(kind, root, split, preprocessing=preprocessing, limit_gt=False,
                           **parse_dataset_options(args.dataset_option))
    count = min(args.report_frames, len(dataset)) if args.report else 0
    keep = {round(i * (len(dataset) - 1) / max(count - 1, 1)) for i in range(count)}
    result = evaluate(method, dataset, protocol.name, batch_size=args.batch_size,
                      workers=args.workers, keep=keep, progress=not args.no_progress,
                      world=world, score_masks=dataset.has_masks)
    if not world.is_main:  # the main process prints and writes every frame's result
        return EXIT_OK
    processes = f" by {world.size} processes" if world.size > 1 else ""
    (width, height), (lo, hi) = preprocessing.size, preprocessing.depth_range
    print(f"{described} on {args.dataset}: {len(dataset)} frames{processes} at "
          f"{width}x{height} ({preprocessing.rgb_resize} colour), input depth limited to "
          f"[{lo:g}, {hi:g}] m")
    if mask_head and not dataset.has_masks:
        print("the model has a transparency head, but the dataset has no masks: its mask "
              "is not scored (shown in the report only)")
    if mask_head and getattr(dataset, "mask_policy", None) == MASK_POLICY_REFERENCE:
        print("note: the mask IoU and F1 are scored against TransCG's reference mask, which "
              "is the whole frame in isolated scenes; --dataset-option "
              f"mask_policy={MASK_POLICY_OBJECTS} scores the objects' masks (the depth "
              "metrics then use them too)")
    print(format_table({method.name: result.summary}, protocol.name))
    if args.out:
        out = Path(args.out)
        write_metrics_json(out / "metrics.json", protocol.name, {method.name: result.summary},
                           {"dataset": args.dataset, "what": described,
                            "size": list(preprocessing.size),
                            "rgb_resize": preprocessing.rgb_resize})
        write_frames_csv(out / "frames.csv", [result])
        written = [out / "metrics.json", out / "frames.csv"]
        if args.report:
            from tode.engine.report import write_report

            written.append(write_report(out, {method.name: result.summary},
                                        {method.name: result.samples}, protocol.name,
                                        title=f"tode eval: {method.name} on {args.dataset}",
                                        notes=[described]))
        print("wrote " + ", ".join(str(p) for p in written))
    return EXIT_OK
