"""``tode live``: complete a RealSense stream as it comes.

    tode live [--serial S | --from-file REC.db3 [--real-time]] [--size 640x480] [--fps 30] \
        [--record OUT.mcap] [--out DIR] [--rerun FILE.rrd] [--no-window] [--limit N] \
        [model options of tode complete]

Opens the first RealSense camera (or ``--serial``), or plays a recording
(``--from-file``, :class:`tode.robots.realsense.RealSenseSource`), completes each frame
with the bundled model or ``--checkpoint``, and shows it (:mod:`tode.robots.window`)
and/or writes it: ``--record`` a ROS 2 bag (:class:`tode.robots.bags.BagSink`), ``--out``
the files ``tode complete`` writes, ``--rerun`` the 3D log. A camera, or ``--real-time``,
drops frames when the model is slower than the camera; a recording is otherwise completed
frame by frame. Prints the frames per second it kept up and where the time went. Ctrl-C
(or closing the window) ends the run cleanly, every output finished with what was written
so far; a second Ctrl-C stops at once.
"""

from __future__ import annotations

import argparse
import re
import signal
import sys
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING

from tode.cli_args import (
    EXIT_OK,
    add_limit_argument,
    add_no_progress_argument,
    add_size_argument,
    parse_size,
)
from tode.errors import InputError
from tode.robots.frames import STREAM_NAME_DIGITS

if TYPE_CHECKING:
    from tode.deploy.completer import Completion
    from tode.deploy.loop import Sink, SourceFrame

#: the names of ``--out``'s files: the frame's name (its index in the stream, zero-padded,
#: :class:`~tode.robots.frames.StreamSource`), then ``_`` or ``.``
OUT_NAME = re.compile(rf"\d{{{STREAM_NAME_DIGITS}}}[_.]")
#: ``--out``: the record of the files written is saved every this many frames
RECORD_EVERY = 30
#: the settings tag of ``--out``'s files in the record (a stream is never resumed)
LIVE_SETTINGS = "live"


class FolderSink:
    """``--out DIR``: per frame the files ``tode complete`` writes (depth PNG, the mask PNG
    of a model with a mask head, picture, PLY; the picture's tiles at most
    :data:`~tode.deploy.files.VIZ_STREAM_TILE_HEIGHT` tall), named by the frame's index
    from 0, and
    the record of them (:class:`tode.deploy.outputs.OutputRecord`, saved every
    :data:`RECORD_EVERY` frames and at the end). A folder holding an earlier run's
    outputs is refused unless ``overwrite`` (then only tode's own, unchanged files are
    replaced: a file of an output's name that tode did not write is refused)."""

    stage = "files"

    def __init__(self, out: Path, viz: bool = True, overwrite: bool = False) -> None:
        from tode.deploy.outputs import MANIFEST_NAME, OutputRecord

        if out.exists() and not out.is_dir():
            raise InputError(f"{out}: output folder is a file")
        self.record = OutputRecord.load(out)
        if self.record.files and not overwrite:
            raise InputError(f"{out}: holds an earlier run's outputs ({MANIFEST_NAME}): "
                             "--overwrite replaces them, or choose another --out")
        for path in out.iterdir() if out.is_dir() else ():
            if OUT_NAME.match(path.name) and not self.record.owns(path):
                raise InputError(f"{path}: exists and is not an unchanged output of tode (it "
                                 "is kept: move it away or choose another --out)")
        out.mkdir(parents=True, exist_ok=True)
        self.out, self.viz = out, viz
        self._unsaved = 0

    def write(self, frame: SourceFrame, completion: Completion) -> None:
        """Write the frame's files (each atomically; none if one fails)."""
        from tode.deploy.files import VIZ_STREAM_TILE_HEIGHT, output_paths, write_outputs

        paths = output_paths(self.out, frame.name, False, False, self.viz, frame.K is not None,
                             completion.mask is not None)
        write_outputs(paths, frame.rgb, frame.write_scale, completion, VIZ_STREAM_TILE_HEIGHT)
        self.record.add(frame.name, paths.values(), LIVE_SETTINGS)
        self._unsaved += 1
        if self._unsaved >= RECORD_EVERY:
            self.close()

    def close(self) -> None:
        """Save the record (each frame's files are complete when written)."""
        self.record.save()
        self._unsaved = 0

    def discard(self) -> None:
        """Frames written stay (each is complete), and so does their record."""
        self.close()


class StopFlag:
    """Ctrl-C sets :attr:`stop` instead of raising, so the frame in hand is finished and
    every output closed; a second Ctrl-C raises KeyboardInterrupt as usual."""

    def __init__(self) -> None:
        self.stop = False
        self._previous = signal.signal(signal.SIGINT, self._handler)

    def _handler(self, signum: int, frame: FrameType | None) -> None:
        if self.stop:
            raise KeyboardInterrupt
        self.stop = True
        print("\ntode live: stopping (Ctrl-C again to stop at once)", file=sys.stderr)

    def restore(self) -> None:
        """Put back the previous handler."""
        signal.signal(signal.SIGINT, self._previous)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``tode live``."""
    from tode.deploy.files import add_overwrite_argument
    from tode.deploy.model_options import add_model_arguments, command_parser
    from tode.robots.realsense import DEFAULT_FPS, DEFAULT_SIZE

    parser = command_parser("tode live", "Complete a RealSense stream (or recording) live.")
    source = parser.add_argument_group("source")
    source.add_argument("--serial", help="the camera's serial number (default: the first)")
    source.add_argument("--from-file", type=Path, metavar="REC",
                        help="play a RealSense recording (.db3, or an older .bag) instead")
    source.add_argument("--real-time", action="store_true",
                        help="play --from-file in real time, dropping frames the model cannot "
                        "keep up with (default: complete every recorded frame)")
    add_size_argument(source, "camera stream size (default %(default)s)",
                      f"{DEFAULT_SIZE[0]}x{DEFAULT_SIZE[1]}")
    source.add_argument("--fps", type=int, default=DEFAULT_FPS,
                        help="camera frame rate (default %(default)s)")
    add_limit_argument(source, "stop after completing N frames", old=("--max-frames",))
    outputs = parser.add_argument_group("outputs")
    outputs.add_argument("--no-window", action="store_true", help="run without the window")
    add_no_progress_argument(outputs)
    outputs.add_argument("--record", type=Path, metavar="OUT.mcap",
                         help="write a ROS 2 bag (.mcap / .db3 file, or a folder): input "
                         "colour, depth and camera info on the RealSense wrapper's topics, "
                         "the completion on /tode/...")
    outputs.add_argument("--out", type=Path, metavar="DIR",
                         help="write the files tode complete writes, per frame")
    outputs.add_argument("--no-viz", action="store_true",
                         help="with --out: skip <name>_viz.png")
    add_overwrite_argument(outputs)
    outputs.add_argument("--rerun", type=Path, metavar="FILE.rrd",
                         help="log every frame in 3D for the Rerun viewer")
    model = parser.add_argument_group("model")
    add_model_arguments(model)
    return parser


def _sinks(args: argparse.Namespace) -> list[Sink]:
    """The outputs asked for, opened (each removed again if a later one fails)."""
    from tode.robots.bags import BagSink
    from tode.robots.rerun_log import RerunLog
    from tode.robots.window import LiveWindow

    makers = []
    if args.record is not None:
        makers.append(lambda: BagSink(args.record))
    if args.out is not None:
        makers.append(lambda: FolderSink(args.out, not args.no_viz, args.overwrite))
    if args.rerun is not None:
        makers.append(lambda: RerunLog(args.rerun))
    if not args.no_window:
        makers.append(LiveWindow)
    sinks: list[Sink] = []
    try:
        for make in makers:
            sinks.append(make())
    except BaseException:
        for sink in sinks:
            sink.discard()
        raise
    return sinks


def main(argv: list[str]) -> int:
    """Run ``tode live``; returns the exit code (bad input raises InputError -> 2)."""
    args = build_parser().parse_args(argv)
    size = parse_size(args.size)
    if args.limit is not None and args.limit < 1:
        raise InputError(f"--limit must be >= 1, got {args.limit}")
    if args.real_time and args.from_file is None:
        raise InputError("--real-time goes with --from-file (a camera is always real time)")

    from tode.deploy import model_options
    from tode.deploy.loop import Progress, StageTimer, complete_frames, warm_up
    from tode.robots.frames import StreamSource
    from tode.robots.realsense import RealSenseSource
    from tode.robots.window import LiveWindow

    camera = RealSenseSource(args.serial, args.from_file,
                             True if args.real_time else None, size, args.fps)
    # the notes are printed once the source and the outputs are open, so that a bad
    # recording or camera stays the one line on stderr
    notes: list[str] = []
    if args.no_window and not (args.record or args.out or args.rerun):
        notes.append("tode live: no window and no output: only the frame rate is shown")
    completer = model_options.load_completer(args, "tode live", notes=notes)
    warm_up(completer)
    timer = StageTimer()
    stop = StopFlag()
    try:
        with camera:
            sinks = _sinks(args)
            for note in notes:
                print(note, file=sys.stderr)
            window = next((s for s in sinks if isinstance(s, LiveWindow)), None)
            result = complete_frames(
                completer, StreamSource(camera), sinks, timer=timer,
                skip=lambda frame, err: f"tode live: {frame.title} failed: {err}",
                progress=Progress("live", disable=args.no_progress, leave=True),
                stop=lambda: stop.stop or (window is not None and window.closed),
                limit=args.limit, overlap=True)
    finally:
        stop.restore()
    seconds = result.seconds
    fps = result.done / seconds if seconds > 0 else 0.0
    print(f"completed {result.done} frame(s) in {seconds:.1f} s: {fps:.1f} frames per "
          f"second kept up; {result.dropped} dropped, {len(result.failed)} failed")
    print(f"tode live: {timer.summary()}", file=sys.stderr)
    return EXIT_OK
