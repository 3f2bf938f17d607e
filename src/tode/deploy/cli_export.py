"""``tode export --checkpoint C --format onnx|torchscript [--size WxH] --out F``: a
checkpoint as a deployable file (:mod:`tode.deploy.export`)."""

from __future__ import annotations

import argparse
from pathlib import Path

from tode.cli_args import EXIT_OK, add_size_argument, parse_size
from tode.errors import InputError


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``tode export``."""
    from tode.deploy.export import FORMATS

    parser = argparse.ArgumentParser(
        prog="tode export", description="Export a checkpoint as an ONNX or TorchScript file "
        "for deployment: inputs rgb (N,3,H,W) and depth (N,1,H,W) metres, batch dynamic, "
        "H and W fixed.")
    parser.add_argument("--checkpoint", required=True, type=Path,
                        help="any checkpoint 'tode eval' takes")
    parser.add_argument("--format", required=True, choices=FORMATS)
    add_size_argument(parser, "input width x height, e.g. 320x240 (default: the checkpoint's)")
    parser.add_argument("--out", required=True, type=Path, help="output file")
    return parser


def main(argv: list[str]) -> int:
    """Run ``tode export``; returns the exit code (bad input raises InputError -> 2)."""
    from tode.deploy.export import SUFFIXES

    args = build_parser().parse_args(argv)
    if args.out.is_dir():
        raise InputError(f"{args.out}: is a folder; give a file name "
                         f"(e.g. model{SUFFIXES[args.format]})")
    if args.out.parent.exists() and not args.out.parent.is_dir():
        raise InputError(f"{args.out.parent}: is a file, not a folder")
    from tode.deploy.export import export_onnx, export_torchscript
    from tode.models import load_checkpoint

    size = parse_size(args.size) if args.size else None
    model = load_checkpoint(args.checkpoint, "cpu")
    size = size or model.preprocessing.size
    if args.format == "onnx":
        export_onnx(model, args.out, size)
    else:
        export_torchscript(model, args.out, size)
    print(f"wrote {args.out} ({args.format}, {size[0]}x{size[1]}, dynamic batch)")
    return EXIT_OK
