"""``tode complete --bag IN --out OUT``: complete the frames of a ROS bag into a new bag,
and ``--rerun FILE.rrd`` (any input) for the 3D log. :func:`add_arguments` adds the
options to ``tode complete``'s parser, :func:`run` runs the bag mode: the frame loop
(:func:`tode.deploy.loop.complete_frames`) from the bag's frames into the new bag
(:func:`tode.robots.bags.complete_bag`)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from tode.cli_args import EXIT_OK
from tode.errors import InputError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``--bag``, ``--rgb-topic``, ``--depth-topic``, ``--info-topic``, ``--no-copy``,
    ``--rerun``."""
    from tode.robots.bags import DEFAULT_DEPTH_TOPIC, DEFAULT_INFO_TOPIC, DEFAULT_RGB_TOPIC

    group = parser.add_argument_group(
        "ROS bags and the 3D log",
        "--bag IN --out OUT.mcap|OUT.db3|OUT_FOLDER: complete a ROS 2 bag (folder, .mcap or "
        ".db3) or ROS 1 .bag into a new ROS 2 bag with the completed depth on "
        "/tode/depth/image_raw (the input's encoding), its camera info and the mask")
    group.add_argument("--bag", type=Path,
                       help="the input bag; --out is then the output bag (not a folder of "
                       "files)")
    group.add_argument("--rgb-topic", default=DEFAULT_RGB_TOPIC,
                       help=f"colour Image/CompressedImage topic (default {DEFAULT_RGB_TOPIC})")
    group.add_argument("--depth-topic", default=DEFAULT_DEPTH_TOPIC,
                       help="depth topic, aligned to colour: 16UC1 mm / 32FC1 m / "
                       f"compressedDepth (default {DEFAULT_DEPTH_TOPIC})")
    group.add_argument("--info-topic", default=DEFAULT_INFO_TOPIC,
                       help=f"CameraInfo topic of the colour camera (default "
                       f"{DEFAULT_INFO_TOPIC})")
    group.add_argument("--no-copy", action="store_true",
                       help="leave the input bag's messages out of the output bag")
    group.add_argument("--rerun", type=Path, metavar="FILE.rrd",
                       help="also log every frame in 3D for the Rerun viewer (rerun FILE.rrd)")


def run(args: argparse.Namespace) -> int:
    """The bag mode of ``tode complete`` (after ``--out`` was checked)."""
    from tode.deploy import model_options
    from tode.deploy.loop import StageTimer, warm_up
    from tode.robots.bags import BagInput, complete_bag
    from tode.robots.rerun_log import RerunLog

    if args.rgb or args.depth or args.folder or args.mask:
        raise InputError("give either --bag or --rgb/--depth/--folder, not both")
    if args.policy == "fill-mask":
        raise InputError("--policy fill-mask needs a mask, which a bag does not give")
    bag = BagInput(args.bag, args.rgb_topic, args.depth_topic, args.info_topic,
                   args.depth_scale)
    bag.scan()  # a bad bag is refused before the model loads
    completer = model_options.load_completer(args, "tode complete")
    warm_up(completer)
    timer = StageTimer()
    sinks = [] if args.rerun is None else [RerunLog(args.rerun)]
    try:
        done, failed, seconds = complete_bag(completer, bag, args.out, copy=not args.no_copy,
                                             sinks=sinks, timer=timer,
                                             progress=not args.no_progress)
    except BaseException:
        for sink in sinks:
            sink.discard()
        raise
    for line in failed:
        print(f"tode complete: failed: {line}", file=sys.stderr)
    summary = (f"completed {done} frame(s) of {args.bag} into {args.out} in {seconds:.1f} s "
               f"({done / seconds:.1f} frames per second)")
    if failed:
        summary += f"; {len(failed)} frame(s) failed"
    print(summary)
    print(f"tode complete: {timer.summary()}", file=sys.stderr)
    return EXIT_OK
