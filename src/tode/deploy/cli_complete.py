"""``tode complete``: complete the depth of your own RGB-D captures.

One pair::

    tode complete [--checkpoint C|NAME] --rgb A_Color.png --depth A_Depth.png \
        [--depth-scale 1000] [--intrinsics K.json] [--mask M.png] --out DIR

Without ``--checkpoint`` the bundled pretrained model completes the frames
(``tode.pretrained``; ``--checkpoint NAME`` picks a bundled model by name).

or a folder of pairs (``--folder DIR``), read like the ``folder`` dataset kind reads them
(:mod:`tode.data.capture`: :func:`~tode.data.capture.find_pairs` pairs the files by the first
of its default patterns that pairs a frame, ``color/{id}.png`` + ``depth/{id}.png``,
RealSense Viewer snapshots ``{id}_Color.png`` + ``{id}_Depth.png``, ..., or by
``--pattern-rgb/--pattern-depth``; :func:`~tode.data.capture.decode_capture` decodes each
pair). Each frame is decoded and resized once (:meth:`Reader.prepare`, then
:meth:`~tode.deploy.completer.DepthCompleter.complete_prepared`). Outputs per frame, in
``--out``:

- ``<name>_depth.png``: uint16 completed depth in the input's scale (``--depth-scale``),
- ``<name>_depth.exr`` / ``<name>_depth.npy`` (with ``--exr`` / ``--npy``): float32 metres,
- ``<name>_mask.png`` (a model with a mask head): 8-bit grey, the predicted transparency
  probability x 255, rounded,
- ``<name>_viz.png``: RGB | raw | completed | change (| transparency, with the outline of
  where the ``auto`` policy uses the network), a shared depth colour bar,
- ``<name>.ply``: the coloured point cloud of the completed depth, when intrinsics are known.

A run gives all of its outputs or none: they are written into a temporary folder beside
``--out`` (:func:`tode.fileio.staged_folder`) and moved into ``--out`` when every frame is
done; a bad input (with ``--on-error raise``), a failed write or Ctrl-C removes them. A
run with ``--shard K/N`` (its share of a folder's frames, :func:`tode.scale.shard_of`) or
``--executor ray`` (Ray actors, :func:`tode.scale.ray_map`, the model loaded once per
actor in the mode this process pinned) publishes each frame as it is written instead
(:func:`publish_frames`), so that several of them can write into one ``--out`` and a
killed one leaves whole frames (docs/scale.md).

Nothing the user has is overwritten (:mod:`tode.deploy.outputs`): an output that would be
an input (the same file, or the same name but for letter case) is refused before the model
loads; ``--out`` keeps a record of the files tode wrote (``tode-outputs.json``), a frame
whose outputs are recorded with the same settings is skipped, and only tode's own
unchanged files are ever replaced (``--overwrite``, for other settings).
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from tode.cli_args import EXIT_OK, SHARD_METAVAR, parse_on_error, parse_shard
from tode.errors import InputError

if TYPE_CHECKING:
    from tode.data.capture import Capture, Intrinsics
    from tode.data.io import NonFinite
    from tode.deploy.completer import DepthCompleter, PreparedFrame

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

    def prepare(self, frame: Frame, completer: DepthCompleter
                ) -> tuple[Capture, PreparedFrame]:
        """The frame's arrays, each file decoded once
        (:func:`tode.data.capture.decode_capture`), and the network inputs
        ``completer`` makes of them (:meth:`~tode.deploy.completer.DepthCompleter.prepare`,
        which checks the sizes); InputError naming the file."""
        from tode.data.capture import decode_capture

        capture = decode_capture(frame.rgb, frame.depth, frame.mask, self.intrinsics,
                                 self.intrinsics_file or "", self.depth_scale, self.nonfinite)
        try:
            prepared = completer.prepare(capture.rgb, capture.depth, capture.K, capture.mask,
                                         nonfinite=self.nonfinite)
        except InputError as err:
            raise InputError(f"{frame.depth}: {err}") from None
        return capture, prepared


def _single_name(rgb: Path) -> str:
    stem = rgb.stem
    for suffix in RGB_NAME_SUFFIXES:
        if stem.endswith(suffix) and len(stem) > len(suffix):
            return stem[: -len(suffix)]
    return stem


def _output_paths(out: Path, name: str, exr: bool, npy: bool, viz: bool, ply: bool,
                  mask: bool = False) -> dict[str, Path]:
    paths = {"png": out / f"{name}_depth.png"}
    if mask:
        paths["mask"] = out / f"{name}_mask.png"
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
                  depth_range: tuple[float, float], mask: np.ndarray | None = None,
                  weight: np.ndarray | None = None) -> np.ndarray:
    """RGB | raw | completed | change panel (uint8 RGB), depth tiles on one colour scale;
    with the (H,W) transparency probability ``mask`` a fifth tile shows it in grey with
    the outline of the region where the ``auto`` policy uses the network (the grown and
    feathered mask: :func:`tode.deploy.policies.auto_weight` > 0, less the pixels where
    the policy's (H,W) ``weight``, ``Completion.weight``, kept the raw depth)."""
    from tode import viz
    from tode.deploy.policies import auto_weight

    lo, hi = viz.depth_range([raw, completed])
    change = np.where(raw > 0, completed - raw, np.nan).astype(np.float32)
    finite = np.abs(change[np.isfinite(change)])
    vmax = max(CHANGE_FLOOR_M, float(np.percentile(finite, CHANGE_PERCENTILE))
               if finite.size else CHANGE_FLOOR_M)
    tiles = [rgb, viz.colorize(raw, lo, hi), viz.colorize(completed, lo, hi),
             viz.error_colorize(change, vmax)]
    titles = ["RGB", "raw (black = missing)", "completed", f"change, ±{vmax:.3g} m"]
    if mask is not None:
        region = auto_weight(mask) > 0
        if weight is not None:
            region &= weight > 0
        tiles.append(viz.probability_colorize(mask, region))
        titles.append("transparency 0-1; green: auto uses the network")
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
    """Write one frame's outputs atomically; if any fails, remove the ones already written.

    The visualisation is drawn and encoded in a second thread while the other files are
    written: its PNG encoding (zlib, which releases the GIL) was the largest stage of a
    cached ``tode complete`` (benchmarks/cold_start.py)."""
    from concurrent.futures import Future, ThreadPoolExecutor

    import cv2

    from tode.fileio import atomic_path
    from tode.geometry import write_ply
    from tode.viz import FAST_PNG_LEVEL, probability_grey, save_png

    def write_viz() -> None:
        save_png(paths["viz"], visualisation(capture.rgb, completion.raw, depth, depth_range,
                                             completion.mask, completion.weight),
                 FAST_PNG_LEVEL)

    depth = completion.depth
    written: list[Path] = []
    viz: Future[None] | None = None
    with ThreadPoolExecutor(max_workers=1) as pool:
        try:
            if "viz" in paths:
                viz = pool.submit(write_viz)
            units = np.clip(np.round(depth * capture.depth_scale), 0,
                            UINT16_MAX).astype(np.uint16)
            with atomic_path(paths["png"]) as tmp:
                if not cv2.imwrite(str(tmp), units):
                    raise OSError(f"{paths['png']}: cannot write the PNG")
            written.append(paths["png"])
            if "mask" in paths:
                save_png(paths["mask"], probability_grey(completion.mask), FAST_PNG_LEVEL)
                written.append(paths["mask"])
            if "exr" in paths:
                _write_exr(paths["exr"], depth)
                written.append(paths["exr"])
            if "npy" in paths:
                with atomic_path(paths["npy"]) as tmp, open(tmp, "wb") as fh:
                    np.save(fh, depth.astype(np.float32))
                written.append(paths["npy"])
            if "ply" in paths:
                points, colors = completion.pointcloud(capture.rgb)
                write_ply(paths["ply"], points, colors)
                written.append(paths["ply"])
            if viz is not None:
                viz.result()
                written.append(paths["viz"])
        except BaseException:
            if viz is not None and paths["viz"] not in written:
                with contextlib.suppress(BaseException):  # its own error is not the news
                    viz.result()
                    written.append(paths["viz"])
            for path in written:
                path.unlink(missing_ok=True)
            raise


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``tode complete`` (files, folders and ``--bag``)."""
    from tode.data.io import DEFAULT_DEPTH_SCALE
    from tode.deploy.completer import DEFAULT_BATCH_SIZE
    from tode.deploy.modes import modes_help
    from tode.robots import cli_bag
    from tode.scale import EXECUTORS, LOCAL, RAY_INSTALL_HINT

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
    parser.add_argument("--batch-size", type=int, default=DEFAULT_BATCH_SIZE,
                        help="frames per forward pass (default %(default)s)")
    parser.add_argument("--exr", action="store_true", help="also write <name>_depth.exr (metres)")
    parser.add_argument("--npy", action="store_true", help="also write <name>_depth.npy (metres)")
    parser.add_argument("--no-viz", action="store_true", help="skip <name>_viz.png")
    parser.add_argument("--nan-as-missing", action="store_true",
                        help="treat NaN/inf depth as missing instead of refusing the file")
    parser.add_argument("--on-error", type=parse_on_error, default="raise", metavar="raise|skip",
                        help="folder mode: stop at a bad frame (default) or skip and count it")
    parser.add_argument("--shard", type=parse_shard, default=None, metavar=SHARD_METAVAR,
                        help="folder mode: complete only share i (0-based) of N, e.g. one task "
                        "of a job array: frame NAME is in share sha256(NAME) mod N; shards may "
                        "run at once into one --out, each frame published as it is written "
                        "(docs/scale.md)")
    parser.add_argument("--executor", choices=EXECUTORS, default=LOCAL,
                        help="folder mode: where the frames are completed: local (this "
                        "process, default) or ray (Ray actors on the cluster ray.init() "
                        "reaches, each loading the model once in the mode chosen here; "
                        f"{RAY_INSTALL_HINT}; --out on a file system every node shares)")
    add_overwrite_argument(parser)
    cli_bag.add_arguments(parser)
    return parser


def _frames_from_args(args: argparse.Namespace) -> tuple[list[Frame], Path | None]:
    """The frames to complete and the intrinsics file (None: none known)."""
    if args.folder is not None:
        from tode.data.capture import fill_pattern, find_intrinsics, find_pairs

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


def add_model_arguments(parser: argparse.ArgumentParser) -> None:
    """The options that choose and run the model (``--checkpoint``, ``--policy``,
    ``--upsample``, ``--engine``, ``--onnx``, ``--precision``, ``--device``, ``--threads``),
    shared by ``tode complete`` (files and ``--bag``) and ``tode live``;
    :func:`load_completer` reads them."""
    from tode.deploy.modes import DEFAULT_CUDA_MODE
    from tode.deploy.policies import DEFAULT_MASK_HEAD_POLICY, DEFAULT_POLICY, POLICIES
    from tode.deploy.runners import ENGINES, PRECISIONS, engines_help
    from tode.deploy.upsample import DEFAULT_UPSAMPLE, UPSAMPLERS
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
                        "missing, the raw depth exactly elsewhere, at any range; "
                        f"{DEFAULT_POLICY} for a model without one: the network everywhere, "
                        "also outside the model's depth range, where it is the network's "
                        "guess clipped to that range). auto-anchored: auto with the network's "
                        "depth first shifted onto the raw depth it keeps around the objects. "
                        "fill-missing: the raw depth wherever it is valid (> 0, any range), "
                        "the network in the holes. auto and auto-anchored need a mask head; "
                        "fill-mask needs --mask")
    parser.add_argument("--upsample", choices=UPSAMPLERS, default=DEFAULT_UPSAMPLE,
                        help="how the network's output is enlarged to the capture's size "
                        f"(default {DEFAULT_UPSAMPLE}: bilinear, then a guided filter on the "
                        "colour image that moves depth steps onto colour edges; bilinear: "
                        "the bilinear resize alone)")
    parser.add_argument("--engine", choices=ENGINES, default=None,
                        help="default: the fastest accuracy-preserving mode this CPU runs "
                        f"(below; {DEFAULT_CUDA_MODE.engine} with --device cuda). "
                        f"{engines_help()}. The ONNX engines run an .onnx (--checkpoint or "
                        "--onnx; else the checkpoint is exported once and cached)")
    parser.add_argument("--onnx", type=Path, help="ONNX file for the onnxruntime / openvino "
                        "engines when --checkpoint is not one")
    parser.add_argument("--precision", choices=PRECISIONS, default=None,
                        help="compute precision (default: the default mode's without --engine, "
                        "else f32), one the engine supports (see --engine); the measured cost "
                        "of each mode is below")
    parser.add_argument("--device", default="cpu", help="torch device (torch engine)")
    parser.add_argument("--threads", type=int, default=None, help="CPU threads")


def model_file(args: argparse.Namespace) -> Path:
    """The checkpoint file that ``--checkpoint`` names: a file, a bundled model's name, or
    (unset) the bundled default (:func:`tode.pretrained.checkpoint_path`)."""
    from tode.pretrained import checkpoint_path, pretrained_path

    return pretrained_path() if args.checkpoint is None else checkpoint_path(args.checkpoint)


def load_completer(args: argparse.Namespace, prog: str, batch_size: int | None = None,
                   notes: list[str] | None = None) -> Any:
    """The :class:`~tode.deploy.completer.DepthCompleter` that the options of
    :func:`add_model_arguments` ask for: without ``--checkpoint`` (or with a bundled
    model's name) the bundled model, ``batch_size`` frames per forward pass (None:
    :data:`~tode.deploy.completer.DEFAULT_BATCH_SIZE`). One stderr line after ``prog``
    names the bundled model (when one is used) and the mode
    (:attr:`~tode.deploy.completer.DepthCompleter.mode_description`), unless
    the user named the mode and it computes in the precision asked for; with ``notes``
    the line is appended there instead (for the caller to print once the inputs are
    checked, so that a bad input stays a one-line error)."""
    from tode.deploy.completer import DEFAULT_BATCH_SIZE, DepthCompleter
    from tode.pretrained import DEFAULT_PRETRAINED

    name = args.checkpoint or DEFAULT_PRETRAINED
    checkpoint = model_file(args)
    bundled = ""
    if checkpoint != Path(name):
        bundled = (f"using the bundled model {name} ({checkpoint.name}; --checkpoint to "
                   "choose another); ")
    completer = DepthCompleter.from_checkpoint(
        checkpoint, args.device, engine=args.engine, precision=args.precision,
        policy=args.policy, threads=args.threads, onnx=args.onnx,
        batch_size=batch_size or DEFAULT_BATCH_SIZE,
        upsample=args.upsample)
    choice = completer.mode_choice
    if args.threads and choice.mode.engine == "torch":  # the ONNX engines take theirs
        import torch

        torch.set_num_threads(args.threads)
    ran = getattr(completer.runner, "precision_ran", choice.mode.precision)
    if bundled or choice.reason or ran != choice.mode.precision:  # named and got: quiet
        line = f"{prog}: {bundled}{completer.mode_description}"
        if notes is None:
            print(line, file=sys.stderr)
        else:
            notes.append(line)
    return completer


def add_overwrite_argument(parser: argparse.ArgumentParser) -> None:
    """``--overwrite``, of every command that writes per-frame files into a folder."""
    from tode.deploy.outputs import MANIFEST_NAME

    parser.add_argument("--overwrite", action="store_true",
                        help="replace the outputs an earlier run wrote into --out with other "
                        f"settings (only tode's own files, listed in its {MANIFEST_NAME} and "
                        "unchanged; without it such a run is refused, and frames written "
                        "with the same settings are skipped)")


def run_settings(args: argparse.Namespace, completer: DepthCompleter,
                 intrinsics: Path | None) -> str:
    """The digest of what makes ``tode complete``'s outputs
    (:func:`tode.deploy.outputs.settings_digest`): the model file, its mode and options,
    the reading rules and the outputs asked for."""
    from tode.deploy.cache import file_digest
    from tode.deploy.outputs import settings_digest

    runner = completer.runner
    model = model_file(args)
    return settings_digest({
        "model": file_digest(model) if model.is_file() else str(model),
        "onnx": file_digest(args.onnx) if args.onnx else None,
        "runner": type(runner).__name__, "precision": getattr(runner, "precision_ran", None),
        "preprocessing": completer.preprocessing.to_dict(), "policy": completer.policy,
        "upsample": completer.upsample, "depth_scale": args.depth_scale,
        "nan_as_missing": args.nan_as_missing, "exr": args.exr, "npy": args.npy,
        "viz": not args.no_viz,
        "intrinsics": file_digest(intrinsics) if intrinsics is not None else None})


def _check_names(frames: list[Frame]) -> None:
    """InputError when two frames would write the same outputs."""
    seen: set[str] = set()
    for frame in frames:
        if frame.name in seen:
            raise InputError(f"{frame.rgb}: two frames are named {frame.name!r}")
        seen.add(frame.name)


@dataclass(frozen=True)
class FolderJob:
    """What every process completing frames of one ``tode complete`` run into ``out``
    needs besides the model: how frames are read, the settings digest recorded with each
    output (:func:`run_settings`), the outputs asked for and the ``--on-error`` rule."""

    out: Path
    reader: Reader
    settings: str
    exr: bool
    npy: bool
    viz: bool
    ply: bool
    on_error: str

    def outputs(self, frame: Frame, folder: Path, mask: bool = True) -> dict[str, Path]:
        """The frame's output files in ``folder``: the ones checked and recorded are the
        ones written (a point cloud where the intrinsics are known, every frame alike)."""
        return _output_paths(folder, frame.name, self.exr, self.npy, self.viz, self.ply, mask)


#: what :func:`completions` yields per completed frame
Completed = tuple[Frame, "Capture", Any]


def completions(completer: DepthCompleter, frames: list[Frame], job: FolderJob,
                on_skip: Any) -> Iterator[Completed]:
    """Each frame read, decoded and resized once and completed, in order, as (frame,
    capture, :class:`~tode.deploy.completer.Completion`); a bad frame raises InputError
    with ``--on-error raise``, else ``on_skip(error)`` is called and it is left out."""
    # the frames read and not yet completed, in order: complete_prepared yields their
    # completions in the order it takes them from prepared()
    pending: deque[tuple[Frame, Capture]] = deque()

    def prepared() -> Iterator[PreparedFrame]:
        for frame in frames:
            try:
                capture, item = job.reader.prepare(frame, completer)
            except InputError as err:
                if job.on_error == "raise":
                    raise
                on_skip(err)
                continue
            pending.append((frame, capture))
            yield item

    for completion in completer.complete_prepared(prepared()):
        frame, capture = pending.popleft()
        yield frame, capture, completion


def passed_through_note(frame: Frame, completer: DepthCompleter) -> str:
    """The stderr line of a frame with no raw depth inside the model's range."""
    lo, hi = completer.depth_range
    return (f"tode complete: {frame.depth}: no raw depth inside the model's {lo:g}-{hi:g} m: "
            "written as it was read (a wrong --depth-scale?)")


#: the prefix of the folder inside ``--out`` where a publishing run writes each frame
#: before it moves the frame's files into place
PUBLISH_STAGE_PREFIX = ".tode-frame-"


def publish_frames(completer: DepthCompleter, frames: list[Frame], job: FolderJob,
                   record: Any, on_skip: Any) -> Iterator[Completed]:
    """Complete ``frames`` and publish each one as soon as its files are written
    (:meth:`tode.deploy.outputs.OutputRecord.publish`: written whole into a temporary
    folder inside ``--out``, recorded, renamed into place), so that several processes
    can write into one folder and a killed one leaves whole frames only; yields what
    :func:`completions` yields, after the frame is published."""
    import shutil
    import tempfile

    job.out.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=PUBLISH_STAGE_PREFIX, dir=job.out))
    try:
        for frame, capture, completion in completions(completer, frames, job, on_skip):
            paths = job.outputs(frame, stage, completion.mask is not None)
            write_outputs(paths, capture, completion, completer.depth_range)
            record.publish(frame.name, paths.values(), job.settings)
            yield frame, capture, completion
    finally:
        shutil.rmtree(stage, ignore_errors=True)


@dataclass(frozen=True)
class ModelSpec:
    """The model of a run as every worker of ``--executor ray`` loads it: the checkpoint
    file, the mode the driver pinned (``engine-precision``) and what the driver's engine
    computes in, and the model options of :func:`add_model_arguments`."""

    checkpoint: Path
    device: str
    mode: str
    precision_ran: str
    policy: str | None
    threads: int | None
    onnx: Path | None
    batch_size: int
    upsample: str

    def load(self) -> DepthCompleter:
        """The completer, in the pinned mode; InputError when this machine's engine
        computes in another precision than the driver's (the record would not say what
        made the outputs)."""
        import socket

        from tode.deploy.completer import DepthCompleter

        completer = DepthCompleter.from_checkpoint(
            self.checkpoint, self.device, mode=self.mode, policy=self.policy,
            threads=self.threads, onnx=self.onnx, batch_size=self.batch_size,
            upsample=self.upsample)
        ran = getattr(completer.runner, "precision_ran", None)
        if ran != self.precision_ran:
            raise InputError(f"{socket.gethostname()}: mode {self.mode} computes in {ran} "
                             f"here but in {self.precision_ran} where tode complete runs: "
                             "give --engine/--precision that every node computes alike")
        return completer


@dataclass
class FrameResult:
    """What a worker reports of one frame: completed or skipped, and its stderr lines."""

    done: int
    skipped: int
    notes: list[str]


class FrameWorker:
    """One Ray worker of ``tode complete --executor ray``: the model loaded once, then
    each frame completed and published into ``--out`` (:func:`publish_frames`)."""

    def __init__(self, spec: ModelSpec, job: FolderJob) -> None:
        from tode.deploy.outputs import OutputRecord

        self.completer = spec.load()
        self.job = job
        self.record = OutputRecord.load(job.out)

    def __call__(self, frame: Frame) -> FrameResult:
        """Complete and publish ``frame``."""
        result = FrameResult(0, 0, [])

        def skip(err: InputError) -> None:
            result.skipped += 1
            result.notes.append(f"tode complete: skipped: {err}")

        for _, _, completion in publish_frames(self.completer, [frame], self.job, self.record,
                                               skip):
            result.done += 1
            if completion.passed_through:
                result.notes.append(passed_through_note(frame, self.completer))
        return result


def _check_scaling(args: argparse.Namespace) -> None:
    """InputError for ``--shard`` / ``--executor ray`` without ``--folder`` or with
    ``--rerun`` under Ray (its log is one process's)."""
    from tode.scale import RAY

    scaled = args.shard is not None or args.executor == RAY
    if scaled and args.folder is None:
        raise InputError("--shard and --executor ray complete a --folder")
    if args.executor == RAY and args.rerun is not None:
        raise InputError("--rerun logs the frames of one process: not with --executor ray")


def main(argv: list[str]) -> int:
    """Run ``tode complete``; returns the exit code (bad input raises InputError -> 2)."""
    args = build_parser().parse_args(argv)
    _check_out(args.out)
    if args.bag is not None:
        from tode.robots import cli_bag

        return cli_bag.run(args)
    _check_scaling(args)
    frames, intrinsics_path = _frames_from_args(args)
    if args.policy == "fill-mask" and any(f.mask is None for f in frames):
        raise InputError("--policy fill-mask needs --mask (or --pattern-mask)")
    _check_names(frames)
    if args.shard is not None:
        from tode.scale import select_shard

        frames = select_shard(frames, args.shard, lambda frame: frame.name)
        if not frames:  # a share of a small folder may hold none (the rule is a hash)
            print(f"tode complete: share {args.shard[0]}/{args.shard[1]} holds none of the "
                  "folder's frames: nothing to do", file=sys.stderr)
            print(f"completed 0 frame(s) into {args.out}")
            return EXIT_OK

    from tqdm import tqdm

    from tode.data.io import read_intrinsics
    from tode.deploy.outputs import JOURNAL_NAME, MANIFEST_NAME, OutputRecord, check_inputs_kept
    from tode.fileio import staged_folder
    from tode.robots.rerun_log import open_log
    from tode.scale import RAY

    nonfinite: NonFinite = "missing" if args.nan_as_missing else "error"
    reader = Reader(None if intrinsics_path is None else read_intrinsics(intrinsics_path),
                    intrinsics_path, args.depth_scale, nonfinite)
    job = FolderJob(args.out, reader, "", args.exr, args.npy, not args.no_viz,
                    intrinsics_path is not None, args.on_error)
    # every check of the outputs before the model loads (a mask's name included)
    inputs = [p for f in frames for p in (f.rgb, f.depth, f.mask) if p is not None]
    check_inputs_kept([*inputs, *([intrinsics_path] if intrinsics_path else [])],
                      [args.out / MANIFEST_NAME, args.out / JOURNAL_NAME,
                       *(p for f in frames for p in job.outputs(f, args.out).values())])
    record = OutputRecord.load(args.out)
    record.compact()  # the frames an earlier publishing run left in the journal
    for frame in frames:
        record.plan(job.outputs(frame, args.out).values(), None, args.overwrite)
    notes: list[str] = []
    completer = load_completer(args, "tode complete", args.batch_size, notes)
    job = replace(job, settings=run_settings(args, completer, intrinsics_path))
    todo = [f for f in frames if record.plan(
        job.outputs(f, args.out, completer.mask_head).values(), job.settings, args.overwrite)]
    written_before = len(frames) - len(todo)
    share = "" if args.shard is None else f" of share {args.shard[0]}/{args.shard[1]}"
    if not todo:
        print(f"tode complete: every frame{share}'s outputs are in {args.out} already, with "
              "the same settings: nothing to do (--overwrite to write them again)",
              file=sys.stderr)
        print(f"completed 0 frame(s) into {args.out}; {written_before} written before")
        return EXIT_OK
    frames = todo
    done = skipped = 0
    if args.executor == RAY:
        from tode.scale import ray_map

        mode = completer.mode_choice.mode
        spec = ModelSpec(model_file(args), args.device, mode.name,
                         getattr(completer.runner, "precision_ran", mode.precision),
                         args.policy, args.threads, args.onnx, args.batch_size, args.upsample)
        del completer  # the workers load their own
        for result in ray_map(FrameWorker, (spec, job), frames, desc="completing",
                              unit="frame", cpus_per_worker=float(args.threads or 1),
                              progress=len(frames) > 1):
            done += result.done
            skipped += result.skipped
            for note in result.notes:
                print(note, file=sys.stderr)
        record.compact()
        if not done:
            raise InputError(f"no usable frame ({skipped} skipped)")
    else:
        # on a terminal only (a log gets no bar), and wiped when it closes, so that an
        # error stays the one line on stderr
        bar = tqdm(total=len(frames), desc="completing", unit="frame", file=sys.stderr,
                   disable=True if len(frames) < 2 else None, leave=False)

        def skip(err: InputError) -> None:
            nonlocal skipped
            bar.write(f"tode complete: skipped: {err}", file=sys.stderr)
            skipped += 1

        published: list[tuple[str, list[Path]]] = []
        with contextlib.ExitStack() as stack:
            stack.enter_context(contextlib.closing(bar))
            if args.shard is None:  # every output moved into --out at the end, or none
                stage = stack.enter_context(staged_folder(args.out))
                stream = completions(completer, frames, job, skip)
            else:  # each frame published as it is written
                stream = publish_frames(completer, frames, job, record, skip)
            log = stack.enter_context(open_log(args.rerun))
            for frame, capture, completion in stream:
                if args.shard is None:
                    paths = job.outputs(frame, stage, completion.mask is not None)
                    write_outputs(paths, capture, completion, completer.depth_range)
                    published.append((frame.name,
                                      [args.out / p.name for p in paths.values()]))
                log.log(frame.name, capture.rgb, completion)
                if completion.passed_through:
                    bar.write(passed_through_note(frame, completer), file=sys.stderr)
                done += 1
                bar.update(1)
            if not done:
                raise InputError(f"no usable frame ({skipped} skipped)")
        for name, paths in published:
            record.add(name, paths, job.settings)
        if args.shard is None:
            record.save()
        else:
            record.compact()
    for note in notes:  # printed once every frame is done, so that an error stays one line
        print(note, file=sys.stderr)
    summary = f"completed {done} frame(s){share} into {args.out}"
    if written_before:
        summary += f"; {written_before} written before with the same settings, kept"
    if skipped:
        summary += f"; skipped {skipped} bad frame(s)"
    print(summary)
    return EXIT_OK
