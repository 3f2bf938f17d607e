"""``tode complete``: complete the depth of your own RGB-D captures.

One pair::

    tode complete [--checkpoint C|NAME] --rgb A_Color.png --depth A_Depth.png \
        [--depth-scale 1000] [--intrinsics K.json] [--mask M.png] --out DIR

Without ``--checkpoint`` the bundled pretrained model completes the frames
(``tode.pretrained``; ``--checkpoint NAME`` picks a bundled model by name).

or a folder of pairs (``--folder DIR``), read like the ``folder`` dataset kind reads them
(:mod:`tode.data.folder`: :func:`~tode.data.folder.find_pairs` pairs the files by the first
of its default patterns that pairs a frame, ``color/{id}.png`` + ``depth/{id}.png``,
RealSense Viewer snapshots ``{id}_Color.png`` + ``{id}_Depth.png``, ..., or by
``--pattern-rgb/--pattern-depth``; :func:`~tode.data.folder.read_capture` decodes each
pair). Outputs per frame, in ``--out``:

- ``<name>_depth.png``: uint16 completed depth in the input's scale (``--depth-scale``),
- ``<name>_depth.exr`` / ``<name>_depth.npy`` (with ``--exr`` / ``--npy``): float32 metres,
- ``<name>_viz.png``: RGB | raw | completed | change, a shared depth colour bar,
- ``<name>.ply``: the coloured point cloud of the completed depth, when intrinsics are known.

Every input is read and checked before the first output is written; each output is written
atomically, and a frame whose outputs cannot all be written leaves none behind.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from tode.cli_args import EXIT_OK
from tode.errors import InputError

if TYPE_CHECKING:
    from tode.data.folder import Capture, Intrinsics
    from tode.data.io import NonFinite

UINT16_MAX = np.iinfo(np.uint16).max
#: suffixes stripped from a colour file's stem to name a single pair's outputs
RGB_NAME_SUFFIXES = ("_Color", "_color", "-color", "_rgb", "_RGB", "_colour")
#: the "change" panel's colour range: this percentile of |completed - raw|, at least the floor
CHANGE_PERCENTILE = 99.0
CHANGE_FLOOR_M = 0.01
#: tiles of the visualisation are enlarged (nearest, integer factor) to at least this height
VIZ_MIN_TILE_HEIGHT = 240


@dataclass
class Frame:
    """One input pair (paths; arrays are read on demand)."""

    name: str
    rgb: Path
    depth: Path
    mask: Path | None = None


@dataclass
class Reader:
    """How every frame is read: the intrinsics (as read from ``intrinsics_file``, or None),
    the depth scale (units per metre of integer depth, None = 1000 for uint16) and the
    NaN/inf rule."""

    intrinsics: Intrinsics | None
    intrinsics_file: Path | None
    depth_scale: float | None
    nonfinite: NonFinite

    def read(self, frame: Frame) -> Capture:
        """The frame's arrays (:func:`tode.data.folder.read_capture`)."""
        from tode.data.folder import read_capture

        return read_capture(frame.rgb, frame.depth, frame.mask, self.intrinsics,
                            self.intrinsics_file or "", self.depth_scale, self.nonfinite)


def _single_name(rgb: Path) -> str:
    stem = rgb.stem
    for suffix in RGB_NAME_SUFFIXES:
        if stem.endswith(suffix) and len(stem) > len(suffix):
            return stem[: -len(suffix)]
    return stem


def _output_paths(out: Path, name: str, exr: bool, npy: bool, viz: bool, ply: bool
                  ) -> dict[str, Path]:
    paths = {"png": out / f"{name}_depth.png"}
    if exr:
        paths["exr"] = out / f"{name}_depth.exr"
    if npy:
        paths["npy"] = out / f"{name}_depth.npy"
    if viz:
        paths["viz"] = out / f"{name}_viz.png"
    if ply:
        paths["ply"] = out / f"{name}.ply"
    return paths


def visualisation(rgb: np.ndarray, raw: np.ndarray, completed: np.ndarray,
                  depth_range: tuple[float, float]) -> np.ndarray:
    """RGB | raw | completed | change panel (uint8 RGB), depth tiles on one colour scale."""
    from tode import viz

    lo, hi = viz.depth_range([raw, completed])
    change = np.where(raw > 0, completed - raw, np.nan).astype(np.float32)
    finite = np.abs(change[np.isfinite(change)])
    vmax = max(CHANGE_FLOOR_M, float(np.percentile(finite, CHANGE_PERCENTILE))
               if finite.size else CHANGE_FLOOR_M)
    tiles = [rgb, viz.colorize(raw, lo, hi), viz.colorize(completed, lo, hi),
             viz.error_colorize(change, vmax)]
    titles = ["RGB", "raw (black = missing)", "completed", f"change, ±{vmax:.3g} m"]
    factor = -(-VIZ_MIN_TILE_HEIGHT // rgb.shape[0])  # ceil: small captures are enlarged
    if factor > 1:
        tiles = [np.repeat(np.repeat(t, factor, axis=0), factor, axis=1) for t in tiles]
    return viz.panel(tiles, titles, colorbar=(lo, hi, "depth (m); change: red = farther"))


def _write_exr(path: Path, depth: np.ndarray) -> None:
    import OpenEXR

    from tode.fileio import atomic_path

    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with atomic_path(path) as tmp, OpenEXR.File(header, {"Z": depth.astype(np.float32)}) as exr:
        exr.write(str(tmp))


def write_outputs(paths: dict[str, Path], capture: Capture, completion: Any,
                  depth_range: tuple[float, float]) -> None:
    """Write one frame's outputs atomically; if any fails, remove the ones already written."""
    import cv2

    from tode.fileio import atomic_path
    from tode.geometry import write_ply
    from tode.viz import save_png

    depth = completion.depth
    written: list[Path] = []
    try:
        units = np.clip(np.round(depth * capture.depth_scale), 0, UINT16_MAX).astype(np.uint16)
        with atomic_path(paths["png"]) as tmp:
            if not cv2.imwrite(str(tmp), units):
                raise OSError(f"{paths['png']}: cannot write the PNG")
        written.append(paths["png"])
        if "exr" in paths:
            _write_exr(paths["exr"], depth)
            written.append(paths["exr"])
        if "npy" in paths:
            with atomic_path(paths["npy"]) as tmp, open(tmp, "wb") as fh:
                np.save(fh, depth.astype(np.float32))
            written.append(paths["npy"])
        if "viz" in paths:
            save_png(paths["viz"], visualisation(capture.rgb, completion.raw, depth, depth_range))
            written.append(paths["viz"])
        if "ply" in paths:
            points, colors = completion.pointcloud(capture.rgb)
            write_ply(paths["ply"], points, colors)
            written.append(paths["ply"])
    except BaseException:
        for path in written:
            path.unlink(missing_ok=True)
        raise


def _build_parser() -> argparse.ArgumentParser:
    from tode.data.io import DEFAULT_DEPTH_SCALE
    from tode.deploy.modes import modes_help
    from tode.robots import cli_bag

    parser = argparse.ArgumentParser(prog="tode complete",
                                     description="Complete the depth of your own RGB-D captures.",
                                     epilog=modes_help(),
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    add_model_arguments(parser)
    parser.add_argument("--rgb", type=Path, help="colour image (one pair)")
    parser.add_argument("--depth", type=Path,
                        help="depth image: uint16 PNG/TIFF, float TIFF/EXR or .npy (metres)")
    parser.add_argument("--mask", type=Path,
                        help="mask image (0/1 or 0/255) for --policy fill-mask")
    parser.add_argument("--folder", type=Path, help="a folder of pairs instead of --rgb/--depth")
    parser.add_argument("--pattern-rgb", help="colour pattern with {id}, e.g. '{id}_Color.png'")
    parser.add_argument("--pattern-depth", help="depth pattern with {id}, e.g. '{id}_Depth.png'")
    parser.add_argument("--pattern-mask", help="mask pattern with {id} (folder mode)")
    parser.add_argument("--depth-scale", type=float, default=None,
                        help=f"depth units per metre of integer depth (default "
                             f"{DEFAULT_DEPTH_SCALE:g} = millimetres for uint16; required for "
                             "8-bit depth; RealSense L515 uses 4000)")
    parser.add_argument("--intrinsics", type=Path,
                        help="intrinsics file (json/yaml/npy/txt); in folder mode default: an "
                             "intrinsics.* / camera_intrinsics.* in the folder")
    parser.add_argument("--out", required=True, type=Path, help="output folder")
    parser.add_argument("--batch-size", type=int, default=1, help="frames per forward pass")
    parser.add_argument("--exr", action="store_true", help="also write <name>_depth.exr (metres)")
    parser.add_argument("--npy", action="store_true", help="also write <name>_depth.npy (metres)")
    parser.add_argument("--no-viz", action="store_true", help="skip <name>_viz.png")
    parser.add_argument("--nan-as-missing", action="store_true",
                        help="treat NaN/inf depth as missing instead of refusing the file")
    parser.add_argument("--on-error", choices=("fail", "skip"), default="fail",
                        help="folder mode: stop at a bad frame (default) or skip and count it")
    cli_bag.add_arguments(parser)
    return parser


def _frames_from_args(args: argparse.Namespace) -> tuple[list[Frame], Path | None]:
    """The frames to complete and the intrinsics file (None: none known)."""
    if args.folder is not None:
        from tode.data.folder import fill_pattern, find_intrinsics, find_pairs

        if args.rgb or args.depth or args.mask:
            raise InputError("give either --folder or --rgb/--depth/--mask, not both")
        pairs = find_pairs(args.folder, args.pattern_rgb, args.pattern_depth)
        if pairs.unpaired:
            print(f"tode complete: {len(pairs.unpaired)} colour file(s) without a depth "
                  f"partner ({pairs.rgb_pattern} + {pairs.depth_pattern}) ignored",
                  file=sys.stderr)
        frames = [Frame(i, args.folder / fill_pattern(pairs.rgb_pattern, i),
                        args.folder / fill_pattern(pairs.depth_pattern, i),
                        None if args.pattern_mask is None
                        else args.folder / fill_pattern(args.pattern_mask, i))
                  for i in pairs.ids]
        return frames, args.intrinsics or find_intrinsics(args.folder)
    if args.rgb is None or args.depth is None:
        raise InputError("give --rgb and --depth (one pair) or --folder DIR")
    return [Frame(_single_name(args.rgb), args.rgb, args.depth, args.mask)], args.intrinsics


def _check_out(out: Path) -> None:
    for parent in (out, *out.parents):
        if parent.exists():
            if not parent.is_dir():
                raise InputError(f"{parent}: output folder is a file")
            return


def resolve_mode(engine: str | None, precision: str | None, device: str) -> tuple[str, str]:
    """(engine, precision) from the flags: unset ones from the default mode
    (:data:`tode.deploy.modes.DEFAULT_MODE`, or ``DEFAULT_CUDA_MODE`` on a CUDA device),
    a precision the user did not give is f32 with an engine they chose."""
    from tode.deploy.modes import DEFAULT_CUDA_MODE, DEFAULT_MODE
    from tode.deploy.runners import DEFAULT_PRECISION

    default = DEFAULT_CUDA_MODE if str(device).startswith("cuda") else DEFAULT_MODE
    if engine is None:
        return default.engine, precision or default.precision
    return engine, precision or DEFAULT_PRECISION


def add_model_arguments(parser: argparse.ArgumentParser) -> None:
    """The options that choose and run the model (``--checkpoint``, ``--policy``,
    ``--engine``, ``--onnx``, ``--precision``, ``--device``, ``--threads``), shared by
    ``tode complete`` and ``tode live``; :func:`load_completer` reads them."""
    from tode.deploy.modes import DEFAULT_CUDA_MODE, DEFAULT_MODE
    from tode.deploy.policies import DEFAULT_MASK_HEAD_POLICY, DEFAULT_POLICY, POLICIES
    from tode.deploy.runners import ENGINES, PRECISIONS
    from tode.pretrained import BUNDLED, DEFAULT_PRETRAINED, list_pretrained

    bundled = "; ".join(f"{name}: {BUNDLED[name][1]}" for name in list_pretrained())
    parser.add_argument("--checkpoint", type=str, default=None, metavar="C|NAME",
                        help="a checkpoint 'tode eval' takes, an .onnx from 'tode export', or "
                        f"the name of a bundled model (default: the bundled "
                        f"{DEFAULT_PRETRAINED}). Bundled: {bundled}")
    parser.add_argument("--policy", choices=POLICIES, default=None,
                        help="what to keep from the raw depth (default: "
                        f"{DEFAULT_MASK_HEAD_POLICY} for a model with a mask head: the network "
                        "on the transparent objects it finds and where the raw depth is "
                        f"missing, the raw depth exactly elsewhere; {DEFAULT_POLICY} for a "
                        "model without one: the network everywhere). auto needs a mask head; "
                        "fill-mask needs --mask")
    parser.add_argument("--engine", choices=ENGINES, default=None,
                        help=f"default {DEFAULT_MODE.engine} on the CPU "
                        f"({DEFAULT_CUDA_MODE.engine} with --device cuda); onnxruntime / "
                        "openvino run an .onnx (--checkpoint or --onnx; else the checkpoint is "
                        "exported once and cached)")
    parser.add_argument("--onnx", type=Path, help="ONNX file for the onnxruntime / openvino "
                        "engines when --checkpoint is not one")
    parser.add_argument("--precision", choices=PRECISIONS, default=None,
                        help=f"compute precision (default: {DEFAULT_MODE.precision} without "
                        "--engine, else f32): torch f32|bf16|f16 (f16 on CUDA only), "
                        "onnxruntime f32, openvino f32|bf16|f16; the measured cost of each "
                        "is below")
    parser.add_argument("--device", default="cpu", help="torch device (torch engine)")
    parser.add_argument("--threads", type=int, default=None, help="CPU threads")


def load_completer(args: argparse.Namespace, prog: str, batch_size: int = 1) -> Any:
    """The :class:`~tode.deploy.completer.DepthCompleter` that the options of
    :func:`add_model_arguments` ask for: without ``--checkpoint`` (or with a bundled
    model's name) the bundled model, named on stderr after ``prog``."""
    import torch

    from tode.deploy.completer import DepthCompleter
    from tode.pretrained import BUNDLED, DEFAULT_PRETRAINED, pretrained_path

    checkpoint = args.checkpoint
    if checkpoint is None or (checkpoint in BUNDLED and not Path(checkpoint).exists()):
        name = checkpoint or DEFAULT_PRETRAINED
        checkpoint = pretrained_path(name)
        print(f"{prog}: using the bundled model {name} ({checkpoint.name}; "
              "--checkpoint to choose another)", file=sys.stderr)
    engine, precision = resolve_mode(args.engine, args.precision, args.device)
    completer = DepthCompleter.from_checkpoint(
        checkpoint, args.device, engine=engine, precision=precision,
        policy=args.policy, threads=args.threads, onnx=args.onnx, batch_size=batch_size)
    if args.threads:
        torch.set_num_threads(args.threads)
    return completer


def main(argv: list[str]) -> int:
    """Run ``tode complete``; returns the exit code (bad input raises InputError -> 2)."""
    args = _build_parser().parse_args(argv)
    _check_out(args.out)
    if args.bag is not None:
        from tode.robots import cli_bag

        return cli_bag.run(args)
    frames, intrinsics_path = _frames_from_args(args)
    if args.policy == "fill-mask" and any(f.mask is None for f in frames):
        raise InputError("--policy fill-mask needs --mask (or --pattern-mask)")

    from tqdm import tqdm

    from tode.data.io import read_intrinsics
    from tode.robots.rerun_log import open_log

    completer = load_completer(args, "tode complete", args.batch_size)
    nonfinite: NonFinite = "missing" if args.nan_as_missing else "error"
    reader = Reader(None if intrinsics_path is None else read_intrinsics(intrinsics_path),
                    intrinsics_path, args.depth_scale, nonfinite)
    # Pass 1: read and check every frame before anything is written.
    good: list[Frame] = []
    skipped = 0
    names: set[str] = set()
    for frame in frames:  # no progress bar: reading is fast and errors must stay one line
        try:
            capture = reader.read(frame)
            try:
                completer.check(capture.rgb, capture.depth, capture.K, capture.mask,
                                nonfinite=nonfinite)
            except InputError as err:
                raise InputError(f"{frame.depth}: {err}") from None
        except InputError as err:
            if args.on_error == "fail":
                raise
            print(f"tode complete: skipped: {err}", file=sys.stderr)
            skipped += 1
            continue
        if frame.name in names:
            raise InputError(f"{frame.rgb}: two frames are named {frame.name!r}")
        names.add(frame.name)
        good.append(frame)
    if not good:
        raise InputError(f"no usable frame ({skipped} skipped)")
    # Pass 2: complete and write, a batch at a time.
    args.out.mkdir(parents=True, exist_ok=True)
    bar = tqdm(total=len(good), desc="completing", unit="frame", disable=len(good) < 2,
               file=sys.stderr)
    with contextlib.closing(bar), open_log(args.rerun) as log:
        for start in range(0, len(good), completer.batch_size):
            chunk = good[start:start + completer.batch_size]
            captures = [reader.read(frame) for frame in chunk]
            completions = completer.complete_batch(
                [c.rgb for c in captures], [c.depth for c in captures],
                None if intrinsics_path is None else [c.K for c in captures],
                None if captures[0].mask is None else [c.mask for c in captures],
                nonfinite=nonfinite)
            for frame, capture, completion in zip(chunk, captures, completions, strict=True):
                paths = _output_paths(args.out, frame.name, args.exr, args.npy,
                                      not args.no_viz, completion.K is not None)
                write_outputs(paths, capture, completion, completer.depth_range)
                log.log(frame.name, capture.rgb, completion)
                bar.update(1)
    summary = f"completed {len(good)} frame(s) into {args.out}"
    if skipped:
        summary += f"; skipped {skipped} bad frame(s)"
    print(summary)
    return EXIT_OK
