"""``tode complete``: complete the depth of your own RGB-D captures.

One pair::

    tode complete [--checkpoint C|NAME] --rgb A_Color.png --depth A_Depth.png \
        [--depth-scale 1000] [--intrinsics K.json] [--mask M.png] --out DIR

Without ``--checkpoint`` the bundled pretrained model completes the frames
(``tode.pretrained``; ``--checkpoint NAME`` picks a bundled model by name).

or a folder of pairs (``--folder DIR``), paired by the first of the data readers' default
patterns that matches (``color/{id}.png`` + ``depth/{id}.png``, RealSense Viewer snapshots
``{id}_Color.png`` + ``{id}_Depth.png``, ...; see ``tode.data.folder.DEFAULT_PATTERNS``) or
by ``--pattern-rgb/--pattern-depth``. Outputs per frame, in ``--out``:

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
from typing import Any

import numpy as np

from tode.errors import InputError

#: units per metre of uint16 depth PNGs when --depth-scale is not given (millimetres)
DEFAULT_DEPTH_SCALE = 1000.0
UINT16_MAX = np.iinfo(np.uint16).max
#: suffixes stripped from a colour file's stem to name a single pair's outputs
RGB_NAME_SUFFIXES = ("_Color", "_color", "-color", "_rgb", "_RGB", "_colour")
#: the "change" panel's colour range: this percentile of |completed - raw|, at least the floor
CHANGE_PERCENTILE = 99.0
CHANGE_FLOOR_M = 0.01
#: tiles of the visualisation are enlarged (nearest, integer factor) to at least this height
VIZ_MIN_TILE_HEIGHT = 240
DEPTH_FILE_SUFFIXES = (".png", ".tif", ".tiff", ".exr", ".npy")
#: relative aspect-ratio difference up to which intrinsics stated for another image size are
#: rescaled rather than refused
ASPECT_TOLERANCE = 0.01


@dataclass
class Frame:
    """One input pair (paths; arrays are read on demand)."""

    name: str
    rgb: Path
    depth: Path
    mask: Path | None = None


@dataclass
class LoadedFrame:
    """One pair as arrays: rgb (H,W,3) uint8, depth (H,W) float32 metres, the depth's scale
    (units per metre, for writing the uint16 output), mask (H,W) bool or None."""

    frame: Frame
    rgb: np.ndarray
    depth: np.ndarray
    scale: float
    mask: np.ndarray | None


def _read_exr_raw(path: Path) -> np.ndarray:
    """An EXR's depth channel as stored (NaN/inf kept, for the checks)."""
    import OpenEXR

    from tode.data.io import EXR_DEPTH_CHANNELS

    try:
        with OpenEXR.File(str(path)) as exr:
            channels = {name: ch.pixels for name, ch in exr.channels().items()}
    except Exception as err:  # the bindings raise plain RuntimeError/OSError on bad files
        raise InputError(f"{path}: cannot read the OpenEXR file ({err})") from err
    name = next((n for n in EXR_DEPTH_CHANNELS if n in channels), None)
    if name is None and len(channels) == 1:
        name = next(iter(channels))
    if name is None:
        raise InputError(f"{path}: no depth channel in the EXR ({', '.join(sorted(channels))})")
    data = channels[name]
    return data[..., 0] if data.ndim == 3 else data


def read_depth_file(path: Path, depth_scale: float | None, nan_as_missing: bool
                    ) -> tuple[np.ndarray, float]:
    """Depth in metres from a uint16 (or, with an explicit scale, uint8) PNG/TIFF, a float
    TIFF/EXR/.npy in metres. Returns ((H,W) float32 metres, the scale to write it back
    with). Unlike the dataset readers it refuses NaN/inf unless ``nan_as_missing``."""
    import cv2

    from tode.data.io import _read_image
    from tode.inference import depth_to_metres

    if not path.is_file():
        raise InputError(f"{path}: file is missing")
    suffix = path.suffix.lower()
    if suffix not in DEPTH_FILE_SUFFIXES:
        raise InputError(f"{path}: unknown depth format (use {', '.join(DEPTH_FILE_SUFFIXES)})")
    if suffix == ".exr":
        data = _read_exr_raw(path)
    elif suffix == ".npy":
        try:
            data = np.squeeze(np.load(path, allow_pickle=False))
        except (OSError, ValueError) as err:
            raise InputError(f"{path}: cannot read the .npy depth ({err})") from err
    else:  # the dataset readers' decoder: OpenCV's pixels, PNGs about twice as fast
        data = _read_image(path, cv2.IMREAD_UNCHANGED, "depth")
    if data.ndim != 2:
        raise InputError(f"{path}: depth has shape {data.shape}; expected one channel")
    if data.dtype == np.uint8 and depth_scale is None:
        raise InputError(f"{path}: 8-bit depth needs an explicit --depth-scale (units per "
                         "metre); 8 bits usually means a preview image, not depth")
    scale = depth_scale or DEFAULT_DEPTH_SCALE
    integer = np.issubdtype(data.dtype, np.integer)
    try:
        metres = depth_to_metres(data, scale if integer else depth_scale,
                                 "missing" if nan_as_missing else "error")
    except InputError as err:
        raise InputError(f"{path}: {str(err).removeprefix('depth: ')}") from None
    return metres, scale


def _read_frame(frame: Frame, depth_scale: float | None, nan_as_missing: bool) -> LoadedFrame:
    from tode.data.io import read_mask, read_rgb

    rgb = read_rgb(frame.rgb)
    depth, scale = read_depth_file(frame.depth, depth_scale, nan_as_missing)
    if depth.shape != rgb.shape[:2]:
        raise InputError(f"{frame.depth}: depth is {depth.shape[1]}x{depth.shape[0]} but "
                         f"colour {frame.rgb.name} is {rgb.shape[1]}x{rgb.shape[0]} pixels")
    mask = None if frame.mask is None else read_mask(frame.mask, "auto")
    if mask is not None and mask.shape != depth.shape:
        raise InputError(f"{frame.mask}: mask is {mask.shape[1]}x{mask.shape[0]} but the "
                         f"images are {depth.shape[1]}x{depth.shape[0]} pixels")
    return LoadedFrame(frame, rgb, depth, scale, mask)


def _intrinsics_for(intrinsics: tuple[np.ndarray, tuple[int, int] | None] | None,
                    path: Path | None, size: tuple[int, int]) -> np.ndarray | None:
    """K for an image of ``size`` (width, height) from ``read_intrinsics``'s (K, stated size),
    scaled when the file states another size of the same aspect ratio."""
    from tode.geometry import scale_intrinsics

    if intrinsics is None:
        return None
    K, stated = intrinsics
    if stated is None or tuple(stated) == size:
        return K
    if abs(stated[0] * size[1] - stated[1] * size[0]) > ASPECT_TOLERANCE * stated[0] * size[1]:
        raise InputError(f"{path}: intrinsics are for {stated[0]}x{stated[1]}, the images are "
                         f"{size[0]}x{size[1]} (another aspect ratio)")
    return scale_intrinsics(K, stated, size)


def _single_name(rgb: Path) -> str:
    stem = rgb.stem
    for suffix in RGB_NAME_SUFFIXES:
        if stem.endswith(suffix) and len(stem) > len(suffix):
            return stem[: -len(suffix)]
    return stem


def find_pairs(root: Path, pattern_rgb: str | None, pattern_depth: str | None,
               pattern_mask: str | None) -> tuple[list[Frame], str, str, list[str]]:
    """Frames of ``root`` paired by id; returns (frames, the patterns used, ids with a
    colour file but no depth partner)."""
    from tode.data.folder import DEFAULT_PATTERNS, match_ids

    if not root.is_dir():
        raise InputError(f"{root}: folder not found")
    if (pattern_rgb is None) != (pattern_depth is None):
        raise InputError("give both --pattern-rgb and --pattern-depth, or neither")
    candidates = [(pattern_rgb, pattern_depth)] if pattern_rgb else list(DEFAULT_PATTERNS)
    for rgb_pattern, depth_pattern in candidates:
        rgb_ids = match_ids(root, rgb_pattern)
        depth_ids = set(match_ids(root, depth_pattern))
        paired = [i for i in rgb_ids if i in depth_ids]
        if paired:
            break
    else:
        tried = "; ".join(f"{r} + {d}" for r, d in candidates)
        raise InputError(f"{root}: no colour/depth pairs found (tried {tried})")
    frames = []
    for frame_id in paired:
        mask = None
        if pattern_mask:
            mask = root / pattern_mask.replace("{id}", frame_id)
        frames.append(Frame(frame_id, root / rgb_pattern.replace("{id}", frame_id),
                            root / depth_pattern.replace("{id}", frame_id), mask))
    unpaired = [i for i in rgb_ids if i not in depth_ids]
    return frames, rgb_pattern, depth_pattern, unpaired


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


def write_outputs(paths: dict[str, Path], loaded: LoadedFrame, completion: Any,
                  depth_range: tuple[float, float]) -> None:
    """Write one frame's outputs atomically; if any fails, remove the ones already written."""
    import cv2

    from tode.fileio import atomic_path
    from tode.geometry import write_ply
    from tode.viz import save_png

    depth = completion.depth
    written: list[Path] = []
    try:
        units = np.clip(np.round(depth * loaded.scale), 0, UINT16_MAX).astype(np.uint16)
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
            save_png(paths["viz"], visualisation(loaded.rgb, completion.raw, depth, depth_range))
            written.append(paths["viz"])
        if "ply" in paths:
            points, colors = completion.pointcloud(loaded.rgb)
            write_ply(paths["ply"], points, colors)
            written.append(paths["ply"])
    except BaseException:
        for path in written:
            path.unlink(missing_ok=True)
        raise


def _build_parser() -> argparse.ArgumentParser:
    from tode.inference import ENGINES, OPENVINO_PRECISIONS
    from tode.pretrained import BUNDLED, DEFAULT_PRETRAINED, list_pretrained

    bundled = "; ".join(f"{name}: {BUNDLED[name][1]}" for name in list_pretrained())
    parser = argparse.ArgumentParser(prog="tode complete",
                                     description="Complete the depth of your own RGB-D captures.")
    parser.add_argument("--checkpoint", type=str, default=None, metavar="C|NAME",
                        help="a checkpoint 'tode eval' takes, an .onnx from 'tode export', or "
                        f"the name of a bundled model (default: the bundled "
                        f"{DEFAULT_PRETRAINED}). Bundled: {bundled}")
    parser.add_argument("--rgb", type=Path, help="colour image (one pair)")
    parser.add_argument("--depth", type=Path, help="depth image: uint16 PNG, EXR or .npy (metres)")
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
    parser.add_argument("--policy", choices=("replace", "fill-mask", "fill-missing"),
                        default="replace", help="what to keep from the raw depth "
                        "(default replace: the network everywhere)")
    parser.add_argument("--engine", choices=ENGINES, default="torch",
                        help="torch (default), or onnxruntime / openvino on an .onnx export")
    parser.add_argument("--onnx", type=Path, help="ONNX file for the onnxruntime / openvino "
                        "engines when --checkpoint is not one")
    parser.add_argument("--precision", choices=OPENVINO_PRECISIONS, default="f32",
                        help="openvino compute precision (bf16: faster on CPUs with AMX, but "
                        "moves a trained network's output by up to centimetres)")
    parser.add_argument("--device", default="cpu", help="torch device (torch engine)")
    parser.add_argument("--threads", type=int, default=None, help="CPU threads")
    parser.add_argument("--batch-size", type=int, default=1, help="frames per forward pass")
    parser.add_argument("--exr", action="store_true", help="also write <name>_depth.exr (metres)")
    parser.add_argument("--npy", action="store_true", help="also write <name>_depth.npy (metres)")
    parser.add_argument("--no-viz", action="store_true", help="skip <name>_viz.png")
    parser.add_argument("--nan-as-missing", action="store_true",
                        help="treat NaN/inf depth as missing instead of refusing the file")
    parser.add_argument("--on-error", choices=("fail", "skip"), default="fail",
                        help="folder mode: stop at a bad frame (default) or skip and count it")
    return parser


def _frames_from_args(args: argparse.Namespace) -> tuple[list[Frame], Path | None]:
    if args.folder is not None:
        if args.rgb or args.depth or args.mask:
            raise InputError("give either --folder or --rgb/--depth/--mask, not both")
        frames, rgb_pattern, depth_pattern, unpaired = find_pairs(
            args.folder, args.pattern_rgb, args.pattern_depth, args.pattern_mask)
        if unpaired:
            print(f"tode complete: {len(unpaired)} colour file(s) without a depth partner "
                  f"({rgb_pattern} + {depth_pattern}) ignored", file=sys.stderr)
        intrinsics = args.intrinsics
        if intrinsics is None:
            from tode.data.folder import find_intrinsics

            intrinsics = find_intrinsics(args.folder)
        return frames, intrinsics
    if args.rgb is None or args.depth is None:
        raise InputError("give --rgb and --depth (one pair) or --folder DIR")
    return [Frame(_single_name(args.rgb), args.rgb, args.depth, args.mask)], args.intrinsics


def _check_out(out: Path) -> None:
    for parent in (out, *out.parents):
        if parent.exists():
            if not parent.is_dir():
                raise InputError(f"{parent}: output folder is a file")
            return


def main(argv: list[str]) -> int:
    """Run ``tode complete``; returns the exit code (bad input raises InputError -> 2)."""
    args = _build_parser().parse_args(argv)
    _check_out(args.out)
    if args.threads is not None and args.threads < 1:
        raise InputError(f"--threads must be >= 1, got {args.threads}")
    if args.batch_size < 1:
        raise InputError(f"--batch-size must be >= 1, got {args.batch_size}")
    frames, intrinsics_path = _frames_from_args(args)
    if args.policy == "fill-mask" and any(f.mask is None for f in frames):
        raise InputError("--policy fill-mask needs --mask (or --pattern-mask)")

    import torch
    from tqdm import tqdm

    from tode.inference import DepthCompleter

    if args.threads:
        torch.set_num_threads(args.threads)
    if args.onnx is not None and args.engine == "torch":
        raise InputError("--onnx needs --engine onnxruntime or openvino")
    if args.precision != "f32" and args.engine != "openvino":
        raise InputError("--precision needs --engine openvino")
    from tode.pretrained import BUNDLED, DEFAULT_PRETRAINED, pretrained_path

    checkpoint = args.checkpoint
    if checkpoint is None or (checkpoint in BUNDLED and not Path(checkpoint).exists()):
        name = checkpoint or DEFAULT_PRETRAINED
        checkpoint = pretrained_path(name)
        print(f"tode complete: using the bundled model {name} ({checkpoint.name}; "
              "--checkpoint to choose another)", file=sys.stderr)
    completer = DepthCompleter.from_checkpoint(
        checkpoint, args.device, engine=args.engine, policy=args.policy,
        threads=args.threads, onnx=args.onnx, precision=args.precision)
    nonfinite = "missing" if args.nan_as_missing else "error"
    from tode.data.io import read_intrinsics

    intrinsics = None if intrinsics_path is None else read_intrinsics(intrinsics_path)
    # Pass 1: read and check every frame before anything is written.
    good: list[tuple[Frame, np.ndarray | None]] = []
    skipped = 0
    names: set[str] = set()
    for frame in frames:  # no progress bar: reading is fast and errors must stay one line
        try:
            loaded = _read_frame(frame, args.depth_scale, args.nan_as_missing)
            K = _intrinsics_for(intrinsics, intrinsics_path, loaded.rgb.shape[1::-1])
            try:
                completer.check(loaded.rgb, loaded.depth, K, loaded.mask, nonfinite=nonfinite)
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
        good.append((frame, K))
    if not good:
        raise InputError(f"no usable frame ({skipped} skipped)")
    # Pass 2: complete and write, a batch at a time.
    args.out.mkdir(parents=True, exist_ok=True)
    bar = tqdm(total=len(good), desc="completing", unit="frame", disable=len(good) < 2,
               file=sys.stderr)
    with contextlib.closing(bar):
        for start in range(0, len(good), args.batch_size):
            chunk = good[start:start + args.batch_size]
            loaded_frames = [_read_frame(f, args.depth_scale, args.nan_as_missing)
                             for f, _ in chunk]
            completions = completer.complete_batch(
                [lf.rgb for lf in loaded_frames], [lf.depth for lf in loaded_frames],
                [K for _, K in chunk] if intrinsics_path else None,
                None if loaded_frames[0].mask is None else [lf.mask for lf in loaded_frames],
                nonfinite=nonfinite, batch_size=args.batch_size)
            for lf, completion in zip(loaded_frames, completions, strict=True):
                paths = _output_paths(args.out, lf.frame.name, args.exr, args.npy,
                                      not args.no_viz, completion.K is not None)
                write_outputs(paths, lf, completion, completer.depth_range)
                bar.update(1)
    summary = f"completed {len(good)} frame(s) into {args.out}"
    if skipped:
        summary += f"; skipped {skipped} bad frame(s)"
    print(summary)
    return 0
