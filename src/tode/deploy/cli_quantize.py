"""``python -m tode.deploy.quantize CHECKPOINT DATA [--method onnxruntime|nncf]
[--accuracy-control] [--split S] [--calibration-frames N] [--selection-frames M]
[--size WxH] [--out F]``: the int8 calibration of a checkpoint (:mod:`tode.deploy.quantize`),
computed on frames of a ``tode synth`` set's ``fit`` split and written beside the
checkpoint.

``--method onnxruntime`` (the default): ONNX Runtime's ranges for the decoder's first
three stages. ``--method nncf``: NNCF's int8 of the whole network (transformer model type;
the ``int8`` extra), kept as a QDQ record; with ``--accuracy-control``, NNCF puts back in
float the layers that cost the most on ``--selection-frames`` other frames of the same
split. Never calibrate or choose layers on a validation or test split: they judge the
result (``benchmarks/int8.py``).

Not the transparency head's threshold (:mod:`tode.engine.calibrate`, chosen in training):
this is what the ``int8`` precision needs to quantize the export.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

from tode.cli_args import EXIT_OK, add_renamed_argument, parse_size
from tode.deploy.quantize import (
    CALIBRATION_SPLIT,
    DEFAULT_CALIBRATION_FRAMES,
    DEFAULT_METHOD,
    METHOD_NNCF,
    METHODS,
    calibration_path,
    compute_int8_calibration,
    dataset_frames,
    selection_frames,
)

#: how the quantizer is run (its ``prog``)
PROG = "python -m tode.deploy.quantize"
#: NNCF's statistics hold about 120 MB per 160x120 frame: its default frames
DEFAULT_NNCF_FRAMES = 30
DEFAULT_SELECTION_FRAMES = 32


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``python -m tode.deploy.quantize``."""
    parser = argparse.ArgumentParser(
        prog=PROG, description=f"``{PROG} CHECKPOINT DATA``: calibrate a checkpoint's int8 "
        "mode on frames of a ``tode synth`` set and write the calibration beside it.")
    parser.add_argument("checkpoint", type=Path)
    parser.add_argument("data", type=Path, help="a `tode synth` folder")
    parser.add_argument("--method", choices=METHODS, default=DEFAULT_METHOD,
                        help="onnxruntime: ranges for the decoder's first three stages; nncf: "
                        "the whole network with NNCF's transformer model type (needs the int8 "
                        "extra, nncf) (default %(default)s)")
    parser.add_argument("--accuracy-control", action="store_true",
                        help="nncf: put back in float the layers that cost the most on the "
                        "selection frames (NNCF's quantize_with_accuracy_control)")
    parser.add_argument("--split", default=CALIBRATION_SPLIT,
                        help=f"its split to calibrate on (default {CALIBRATION_SPLIT}: never a "
                        "validation or test split)")
    add_renamed_argument(parser, "--calibration-frames", "--frames", type=int, default=None,
                         metavar="N",
                         help="frames of the split the ranges are computed on, evenly spaced "
                         f"(default {DEFAULT_CALIBRATION_FRAMES}; {DEFAULT_NNCF_FRAMES} with "
                         "nncf, whose statistics hold about 120 MB a 160x120 frame)")
    parser.add_argument("--selection-frames", type=int, default=DEFAULT_SELECTION_FRAMES,
                        metavar="M", help="with --accuracy-control: other frames of the same "
                        "split the layers are scored on (default %(default)s)")
    parser.add_argument("--size", default=None, metavar="WxH",
                        help="export size (default the checkpoint's; an nncf record applies "
                        "to exports of its size only)")
    parser.add_argument("--out", type=Path, default=None,
                        help="calibration file (default: beside the checkpoint)")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the quantizer's calibration; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    import dataclasses

    from tode.deploy.export import export_onnx
    from tode.models import load_checkpoint

    nncf = args.method == METHOD_NNCF
    if args.accuracy_control and not nncf:
        parser.error("--accuracy-control needs --method nncf")
    if nncf:
        from tode.deploy.nncf_int8 import import_nncf

        import_nncf()  # the one-line error before any work
    model = load_checkpoint(args.checkpoint, "cpu")
    size = parse_size(args.size) if args.size else tuple(model.preprocessing.size)
    count = args.calibration_frames or (DEFAULT_NNCF_FRAMES if nncf else
                                        DEFAULT_CALIBRATION_FRAMES)
    preprocessing = dataclasses.replace(model.preprocessing, size=size)
    out = args.out or calibration_path(args.checkpoint)
    with tempfile.TemporaryDirectory(prefix="tode-calibrate-") as folder:
        onnx_path = Path(folder) / "model.onnx"
        export_onnx(model, onnx_path, size)
        frames = dataset_frames(model, args.data, args.split, count, preprocessing)
        if nncf:
            from tode.deploy.nncf_int8 import compute_nncf_calibration

            selection = (selection_frames(model, args.data, args.split, args.selection_frames,
                                          count) if args.accuracy_control else None)
            compute_nncf_calibration(onnx_path, frames, out, selection=selection,
                                     source=f"{args.data}:{args.split}",
                                     log=lambda line: print(line, file=sys.stderr))
        else:
            compute_int8_calibration(onnx_path, frames, out)
    print(f"wrote {out} ({args.method}, {len(frames)} frames of {args.data}:{args.split}"
          + (f", {args.selection_frames} selection frames" if args.accuracy_control else "")
          + ")")
    return EXIT_OK
