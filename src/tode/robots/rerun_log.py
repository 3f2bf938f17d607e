"""The 3D log of completed frames: an ``.rrd`` file for the Rerun viewer (rerun-sdk, the
``rerun`` extra). ``rerun FILE.rrd`` then shows the scene in 3D and in time.

Per frame, on the timelines :data:`FRAME_TIMELINE` (0, 1, ...) and :data:`TIME_TIMELINE`
(the capture time, when known):

- ``world/camera``: the pinhole model (K, the image size; x right, y down, z forward),
- ``world/camera/rgb``, ``.../raw``, ``.../completed`` (depth images in metres, 0 =
  missing), ``.../mask`` (the transparency probability x 255, models with a mask head),
- ``world/points``: the completed depth's points coloured by the image, every
  :data:`POINT_STRIDE`-th pixel in each direction (metres, the camera frame),
- ``frames``: the frame's name as a text log.

The file opens with a layout of its own (a 3D view beside the images). It is written
to a temporary file beside the target and renamed when complete.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from tode.errors import InputError
from tode.robots.frames import NS_PER_S, completion_mask, require

if TYPE_CHECKING:
    from tode.deploy.loop import SourceFrame

RRD_SUFFIX = ".rrd"
APPLICATION_ID = "tode"
FRAME_TIMELINE = "frame"
TIME_TIMELINE = "capture_time"
#: stamps after this (2001-09-09 in ns since 1970) are wall-clock times, shown as dates;
#: earlier ones (a device's own clock) as durations from its start
EPOCH_STAMP_MIN_NS = 1_000_000_000 * NS_PER_S
#: the point cloud keeps every POINT_STRIDE-th pixel in x and y (2: a quarter of the
#: pixels, 77k points at 640x480)
POINT_STRIDE = 2
#: point radius in the 3D view, in ui points (negative = screen-space size in rerun)
POINT_RADIUS_UI = -1.5
#: where the 3D view's eye starts, in units of the scene's depth, in the camera frame
#: (x right, y down, z forward): to the left of, above and behind the camera
EYE_OFFSET = (-0.8, -0.9, -0.3)
CAMERA = "world/camera"
IMAGES = ("rgb", "raw", "completed", "mask")


def _blueprint(images_logged: tuple[str, ...], size: tuple[int, int], depth_m: float
               ) -> Any:
    """The layout the file opens with: the 3D scene, seen from above and beside the
    camera towards the first frame's median depth ``depth_m`` (metres), beside the images
    logged, each showing the whole ``size`` (width, height) image."""
    rrb = require("rerun.blueprint")
    bounds = rrb.VisualBounds2D(x_range=[0, size[0]], y_range=[0, size[1]])
    images = [rrb.Spatial2DView(name=name, origin=f"{CAMERA}/{name}", visual_bounds=bounds)
              for name in images_logged]
    eye = rrb.EyeControls3D(position=[d * depth_m for d in EYE_OFFSET],
                            look_target=[0.0, 0.0, depth_m], eye_up=[0.0, -1.0, 0.0])
    scene = rrb.Spatial3DView(name="3D", origin="world", eye_controls=eye,
                              contents=["+ /world/**",
                                        *(f"- /{CAMERA}/{name}" for name in IMAGES[1:])])
    return rrb.Blueprint(rrb.Horizontal(scene, rrb.Vertical(*images), column_shares=[3, 2]),
                         collapse_panels=True)


class RerunLog:
    """An ``.rrd`` log of completed frames (see the module's docstring for its entities).

    Use :meth:`log` per frame (or, as a :class:`~tode.deploy.loop.Sink` of the frame loop,
    :meth:`write`), then :meth:`close`; :meth:`discard` leaves no file. ``path`` must end
    in ``.rrd``.
    """

    stage = "rerun"

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        if self.path.suffix != RRD_SUFFIX:
            raise InputError(f"{self.path}: a Rerun log's name ends in {RRD_SUFFIX}")
        if self.path.is_dir():
            raise InputError(f"{self.path}: is a folder")
        self.rr = require("rerun")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{self.path.stem}.", suffix=f".part{RRD_SUFFIX}",
                                   dir=self.path.parent)
        os.close(fd)
        self.tmp = Path(tmp)
        self.rec = self.rr.RecordingStream(APPLICATION_ID)
        self.rec.save(self.tmp)
        self.rec.log("world", self.rr.ViewCoordinates.RDF, static=True)
        self.count = 0

    def log(self, name: str, rgb: np.ndarray, completion: Any, stamp_ns: int | None = None
            ) -> None:
        """Log one frame: ``rgb`` (H,W,3) uint8 and its
        :class:`~tode.deploy.completer.Completion` (depth, raw, K, and mask if any)."""
        from tode import viz
        from tode.geometry import pointcloud_from_depth, scale_intrinsics

        rr, rec = self.rr, self.rec
        rec.set_time(FRAME_TIMELINE, sequence=self.count)
        if stamp_ns is not None:
            if stamp_ns >= EPOCH_STAMP_MIN_NS:
                rec.set_time(TIME_TIMELINE, timestamp=np.datetime64(int(stamp_ns), "ns"))
            else:
                rec.set_time(TIME_TIMELINE, duration=np.timedelta64(int(stamp_ns), "ns"))
        self.count += 1
        height, width = completion.depth.shape
        rec.log("frames", rr.TextLog(name))
        if completion.K is not None:
            rec.log(CAMERA, rr.Pinhole(image_from_camera=completion.K, width=width,
                                       height=height, camera_xyz=rr.ViewCoordinates.RDF))
        rec.log(f"{CAMERA}/rgb", rr.Image(rgb))
        scale = viz.depth_range([completion.raw, completion.depth])  # one scale for both
        rec.log(f"{CAMERA}/raw", rr.DepthImage(completion.raw, meter=1.0, colormap="turbo",
                                               depth_range=scale))
        rec.log(f"{CAMERA}/completed", rr.DepthImage(completion.depth, meter=1.0,
                                                     colormap="turbo", depth_range=scale))
        mask = completion_mask(completion)
        if mask is not None:
            rec.log(f"{CAMERA}/mask", rr.Image(mask))
        if self.count == 1:  # the layout, once the first frame shows what it holds
            valid = completion.depth[completion.depth > 0]
            rec.send_blueprint(_blueprint(IMAGES if mask is not None else IMAGES[:-1],
                                          (width, height),
                                          float(np.median(valid)) if valid.size else 1.0))
        if completion.K is not None:
            step = POINT_STRIDE
            sub = completion.depth[::step, ::step]
            K = scale_intrinsics(completion.K, (width, height), (width / step, height / step))
            points, colors = pointcloud_from_depth(sub, K, rgb[::step, ::step])
            rec.log("world/points", rr.Points3D(points, colors=colors, radii=POINT_RADIUS_UI))

    def write(self, frame: SourceFrame, completion: Any) -> None:
        """:meth:`log` a frame of the frame loop (by its title, at its stamp if it has
        one)."""
        self.log(frame.title, frame.rgb, completion, frame.stamp_ns)

    def close(self) -> None:
        """Write everything out and move the file into place."""
        from tode.fileio import publish

        self.rec.flush()
        self.rec.disconnect()
        publish(self.tmp, self.path)

    def discard(self) -> None:
        """Stop logging and remove the unfinished file."""
        with contextlib.suppress(Exception):
            self.rec.disconnect()
        self.tmp.unlink(missing_ok=True)
