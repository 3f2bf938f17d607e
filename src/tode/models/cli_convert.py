"""``tode convert --official IN --out OUT.safetensors``: the authors' weights -> ours."""

from __future__ import annotations

import argparse

from tode.cli_args import EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``tode convert``."""
    parser = argparse.ArgumentParser(
        prog="tode convert",
        description="Convert the TODE-Trans authors' checkpoint (.tar/.pth) into tode's "
                    "safetensors format (weights plus the model config).")
    parser.add_argument("--official", required=True, metavar="IN",
                        help="the authors' checkpoint, e.g. transcg_checkpoint.tar")
    parser.add_argument("--out", required=True, metavar="OUT.safetensors")
    return parser


def main(argv: list[str]) -> int:
    """Convert the authors' ``.tar``/``.pth`` into our safetensors format."""
    args = build_parser().parse_args(argv)

    from tode.errors import InputError
    from tode.models import load_official_checkpoint, save_checkpoint

    if not args.out.endswith(".safetensors"):
        raise InputError(f"{args.out}: output must end in .safetensors")
    model = load_official_checkpoint(args.official)
    # with the authors' preprocessing (320x240, [0, 10] m, bilinear colour), which loading
    # the .tar itself gives the network, so both files score the same
    save_checkpoint(model, args.out)
    print(f"wrote {args.out} ({sum(p.numel() for p in model.parameters()):,} parameters, "
          "bn_eps=official)")
    return EXIT_OK
