"""``python -m tode.deploy.quantize CHECKPOINT DATA [--split S] [--calibration-frames N]
[--out F]``: the int8 calibration of a checkpoint (:mod:`tode.deploy.quantize`), computed
on frames of a ``tode synth`` set and written beside the checkpoint.

Not the transparency head's threshold (:mod:`tode.engine.calibrate`, chosen in training):
this is the range of each quantized tensor that the ``int8`` precision needs.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from tode.cli_args import EXIT_OK, add_renamed_argument
from tode.deploy.quantize import (
    CALIBRATION_SPLIT,
    DEFAULT_CALIBRATION_FRAMES,
    calibration_path,
    compute_int8_calibration,
    dataset_frames,
)

#: how the quantizer is run (its ``prog``)
PROG = "python -m tode.deploy.quantize"


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``python -m tode.deploy.quantize``."""
    parser = argparse.ArgumentParser(
        prog=PROG, description=f"``{PROG} CHECKPOINT DATA``: calibrate a checkpoint's int8 "
        "mode on frames of a ``tode synth`` set and write the calibration beside it.")
    parser.add_argument("checkpoint", type=Path)
    parser.add_argument("data", type=Path, help="a `tode synth` folder")
    parser.add_argument("--split", default=CALIBRATION_SPLIT,
                        help=f"its split to calibrate on (default {CALIBRATION_SPLIT}: never a "
                        "test split)")
    add_renamed_argument(parser, "--calibration-frames", "--frames", type=int,
                         default=DEFAULT_CALIBRATION_FRAMES, metavar="N",
                         help="frames of the split the ranges are computed on, evenly spaced "
                         "(default %(default)s)")
    parser.add_argument("--out", type=Path, default=None,
                        help="calibration file (default: beside the checkpoint)")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the quantizer's calibration; returns the exit code."""
    args = build_parser().parse_args(argv)
    from tode.deploy.export import export_onnx
    from tode.models import load_checkpoint

    model = load_checkpoint(args.checkpoint, "cpu")
    size = model.preprocessing.size
    out = args.out or calibration_path(args.checkpoint)
    with tempfile.TemporaryDirectory(prefix="tode-calibrate-") as folder:
        onnx_path = Path(folder) / "model.onnx"
        export_onnx(model, onnx_path, size)
        frames = dataset_frames(model, args.data, args.split, args.calibration_frames)
        compute_int8_calibration(onnx_path, frames, out)
    print(f"wrote {out} ({len(frames)} frames of {args.data}:{args.split})")
    return EXIT_OK
