"""``tode convert --official IN --out OUT.safetensors``: the authors' weights -> ours."""

from __future__ import annotations

import argparse


def main(argv: list[str]) -> int:
    """Convert the authors' ``.tar``/``.pth`` into our safetensors format."""
    parser = argparse.ArgumentParser(
        prog="tode convert",
        description="Convert the TODE-Trans authors' checkpoint (.tar/.pth) into tode's "
                    "safetensors format (weights plus the model config).")
    parser.add_argument("--official", required=True, metavar="IN",
                        help="the authors' checkpoint, e.g. transcg_checkpoint.tar")
    parser.add_argument("--out", required=True, metavar="OUT.safetensors")
    args = parser.parse_args(argv)

    from tode.errors import InputError
    from tode.models import load_official_checkpoint, save_checkpoint

    if not args.out.endswith(".safetensors"):
        raise InputError(f"{args.out}: output must end in .safetensors")
    model = load_official_checkpoint(args.official)
    # the authors train and test at 320x240 with depth in [0, 10] m
    save_checkpoint(model, args.out, data={"size": [320, 240], "depth_range": [0.0, 10.0],
                                           "source": "official"})
    print(f"wrote {args.out} ({sum(p.numel() for p in model.parameters()):,} parameters, "
          "bn_eps=official)")
    return 0
