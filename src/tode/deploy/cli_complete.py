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
pair). The frames go through the one frame loop (:func:`tode.deploy.loop.complete_frames`)
from :class:`~tode.deploy.files.FilesSource` (each frame decoded once, depth in metres)
into the files sinks of :mod:`tode.deploy.files`; ``--bag`` is the same loop from a bag
into a bag (:mod:`tode.robots.cli_bag`). Outputs per frame, in ``--out``:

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
(:class:`~tode.deploy.files.PublishedFiles`), so that several of them can write into one
``--out`` and a killed one leaves whole frames (docs/scale.md).

Nothing the user has is overwritten (:mod:`tode.deploy.outputs`): an output that would be
an input (the same file, or the same name but for letter case) is refused before the model
loads; ``--out`` keeps a record of the files tode wrote (``tode-outputs.json``), a frame
whose outputs are recorded with the same settings is skipped, and only tode's own
unchanged files are ever replaced (``--overwrite``, for other settings).
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

from tode.cli_args import (
    EXIT_OK,
    SHARD_METAVAR,
    add_no_progress_argument,
    parse_on_error,
    parse_shard,
)

# the names this module held before the frame loop had its own modules, still imported
# from here (tode.deploy.files, tode.deploy.model_options)
from tode.deploy.files import (
    CHANGE_FLOOR_M,
    CHANGE_PERCENTILE,
    PUBLISH_STAGE_PREFIX,
    UINT16_MAX,
    VIZ_MIN_TILE_HEIGHT,
    FolderJob,
    Reader,
    add_overwrite_argument,
    output_paths,
    visualisation,
    write_outputs,
)
from tode.deploy.files import PairFiles as Frame
from tode.deploy.model_options import (
    ModelSpec,
    add_model_arguments,
    load_completer,
    model_file,
    run_settings,
)
from tode.errors import InputError

if TYPE_CHECKING:
    from tode.data.io import NonFinite
    from tode.deploy.completer import Completion, DepthCompleter
    from tode.deploy.loop import FrameFailure, Sink, SourceFrame
    from tode.deploy.outputs import OutputRecord

__all__ = ["CHANGE_FLOOR_M", "CHANGE_PERCENTILE", "PUBLISH_STAGE_PREFIX",
           "RGB_NAME_SUFFIXES", "UINT16_MAX", "VIZ_MIN_TILE_HEIGHT", "FolderJob", "Frame",
           "FrameResult", "FrameWorker", "ModelSpec", "Reader", "add_model_arguments",
           "add_overwrite_argument", "build_parser", "load_completer", "main", "model_file",
           "output_paths", "passed_through_note", "run_settings", "visualisation",
           "write_outputs"]

#: suffixes stripped from a colour file's stem to name a single pair's outputs
RGB_NAME_SUFFIXES = ("_Color", "_color", "-color", "_rgb", "_RGB", "_colour")


def _single_name(rgb: Path) -> str:
    stem = rgb.stem
    for suffix in RGB_NAME_SUFFIXES:
        if stem.endswith(suffix) and len(stem) > len(suffix):
            return stem[: -len(suffix)]
    return stem


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``tode complete`` (files, folders and ``--bag``)."""
    from tode.data.io import DEFAULT_DEPTH_SCALE
    from tode.deploy.completer import DEFAULT_BATCH_SIZE
    from tode.deploy.model_options import command_parser
    from tode.robots import cli_bag  # the command layer: --bag is tode.robots' mode
    from tode.scale import EXECUTORS, LOCAL, RAY_INSTALL_HINT

    parser = command_parser("tode complete", "Complete the depth of your own RGB-D captures.")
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
    add_no_progress_argument(parser)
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


def _check_names(frames: list[Frame]) -> None:
    """InputError when two frames would write the same outputs."""
    seen: set[str] = set()
    for frame in frames:
        if frame.name in seen:
            raise InputError(f"{frame.rgb}: two frames are named {frame.name!r}")
        seen.add(frame.name)


def passed_through_note(frame: SourceFrame, completer: DepthCompleter) -> str:
    """The stderr line of a frame with no raw depth inside the model's range."""
    lo, hi = completer.depth_range
    return (f"tode complete: {frame.where}: no raw depth inside the model's {lo:g}-{hi:g} m: "
            "written as it was read (a wrong --depth-scale?)")


def _skipped(_frame: SourceFrame | FrameFailure, error: InputError) -> str:
    """The stderr line of a frame ``--on-error skip`` leaves out."""
    return f"tode complete: skipped: {error}"


@dataclass
class FrameResult:
    """What a worker reports of one frame: completed or skipped, and its stderr lines."""

    done: int
    skipped: int
    notes: list[str]


class FrameWorker:
    """One Ray worker of ``tode complete --executor ray``: the model loaded once, then
    each frame completed by the frame loop and published into ``--out``
    (:class:`~tode.deploy.files.PublishedFiles`)."""

    def __init__(self, spec: ModelSpec, job: FolderJob) -> None:
        from tode.deploy.outputs import OutputRecord

        self.completer = spec.load()
        self.job = job
        self.record = OutputRecord.load(job.out)

    def __call__(self, frame: Frame) -> FrameResult:
        """Complete and publish ``frame``."""
        from tode.deploy.files import FilesSource, PublishedFiles
        from tode.deploy.loop import complete_frames

        notes: list[str] = []

        def skip(item: SourceFrame | FrameFailure, error: InputError) -> None:
            notes.append(_skipped(item, error))

        def note(item: SourceFrame, completion: Completion) -> None:
            if completion.passed_through:
                notes.append(passed_through_note(item, self.completer))

        result = complete_frames(
            self.completer, FilesSource([frame], self.job.reader),
            [PublishedFiles(self.job, self.record)],
            skip=None if self.job.on_error == "raise" else skip, note=note)
        return FrameResult(result.done, len(result.failed), notes)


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

    from tode.data.io import read_intrinsics
    from tode.deploy import model_options
    from tode.deploy.outputs import JOURNAL_NAME, MANIFEST_NAME, OutputRecord, check_inputs_kept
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
                       *(p for f in frames for p in job.outputs(f.name, args.out).values())])
    record = OutputRecord.load(args.out)
    record.compact()  # the frames an earlier publishing run left in the journal
    for frame in frames:
        record.plan(job.outputs(frame.name, args.out).values(), None, args.overwrite)
    notes: list[str] = []
    completer = model_options.load_completer(args, "tode complete", args.batch_size, notes)
    job = replace(job, settings=model_options.run_settings(args, completer, intrinsics_path))
    todo = [f for f in frames if record.plan(
        job.outputs(f.name, args.out, completer.mask_head).values(), job.settings,
        args.overwrite)]
    written_before = len(frames) - len(todo)
    share = "" if args.shard is None else f" of share {args.shard[0]}/{args.shard[1]}"
    if not todo:
        print(f"tode complete: every frame{share}'s outputs are in {args.out} already, with "
              "the same settings: nothing to do (--overwrite to write them again)",
              file=sys.stderr)
        print(f"completed 0 frame(s) into {args.out}; {written_before} written before")
        return EXIT_OK
    frames = todo
    if args.executor == RAY:
        done, skipped = _complete_on_ray(args, completer, job, frames)
        record.compact()
    else:
        done, skipped = _complete_here(args, completer, job, record, frames)
    for note in notes:  # printed once every frame is done, so that an error stays one line
        print(note, file=sys.stderr)
    summary = f"completed {done} frame(s){share} into {args.out}"
    if written_before:
        summary += f"; {written_before} written before with the same settings, kept"
    if skipped:
        summary += f"; skipped {skipped} bad frame(s)"
    print(summary)
    return EXIT_OK


def _no_usable_frame(skipped: int) -> InputError:
    """The error of a run that completed none of its ``skipped`` bad frames."""
    return InputError(f"no usable frame ({skipped} skipped)")


def _complete_here(args: argparse.Namespace, completer: DepthCompleter, job: FolderJob,
                   record: OutputRecord, frames: list[Frame]) -> tuple[int, int]:
    """The frame loop in this process (:func:`tode.deploy.loop.complete_frames`) from the
    files into the staged folder, or, with ``--shard``, each frame published as it is
    written (then the journal compacted); (frames completed, frames skipped)."""
    from tode.deploy.files import FilesSource, PublishedFiles, StagedFiles
    from tode.deploy.loop import Progress, complete_frames

    sinks: list[Sink] = []
    try:
        # every output moved into --out at the end, or none; or each frame published
        sinks.append(StagedFiles(job, record) if args.shard is None
                     else PublishedFiles(job, record))
        if args.rerun is not None:
            from tode.robots.rerun_log import RerunLog  # the command layer dispatches

            sinks.append(RerunLog(args.rerun))
    except BaseException:
        for sink in sinks:
            sink.discard()
        raise

    def note(frame: SourceFrame, completion: Completion) -> str | None:
        return passed_through_note(frame, completer) if completion.passed_through else None

    # the bar on a terminal only (a log gets no bar)
    result = complete_frames(
        completer, FilesSource(frames, job.reader), sinks,
        skip=None if job.on_error == "raise" else _skipped, note=note,
        progress=Progress("completing", len(frames),
                          True if args.no_progress or len(frames) < 2 else None),
        nothing_done=lambda failed: _no_usable_frame(len(failed)), overlap=True)
    if args.shard is not None:
        record.compact()
    return result.done, len(result.failed)


def _complete_on_ray(args: argparse.Namespace, completer: DepthCompleter, job: FolderJob,
                     frames: list[Frame]) -> tuple[int, int]:
    """The frames completed by Ray workers (:class:`FrameWorker`, each loading the model
    in the mode ``completer`` runs); (frames completed, frames skipped)."""
    from tode.scale import ray_map

    spec = ModelSpec.of(args, completer)
    done = skipped = 0
    for result in ray_map(FrameWorker, (spec, job), frames, desc="completing",
                          unit="frame", cpus_per_worker=float(args.threads or 1),
                          progress=len(frames) > 1 and not args.no_progress):
        done += result.done
        skipped += result.skipped
        for note in result.notes:
            print(note, file=sys.stderr)
    if not done:
        raise _no_usable_frame(skipped)
    return done, skipped
