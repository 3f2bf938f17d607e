"""Frames from users' files and completions into files: the source and the sinks of
``tode complete`` with ``--rgb/--depth`` or ``--folder`` (the loop is
:func:`tode.deploy.loop.complete_frames`), and the files ``tode live --out`` writes too.

- :class:`FilesSource`: each pair (:class:`PairFiles`) decoded once
  (:func:`tode.data.capture.decode_capture`: depth in metres as it is read);
- :func:`output_paths` / :meth:`FolderJob.outputs`: a frame's files, ``<name>_depth.png``
  (uint16 in the input's scale), ``<name>_mask.png`` (a model with a mask head),
  ``<name>_depth.exr`` / ``.npy`` (float32 metres), ``<name>_viz.png``
  (:func:`visualisation`) and ``<name>.ply``; :func:`write_outputs` writes them, all or
  none;
- the sinks: :class:`StagedFiles` (every frame moved into ``--out`` at the end, or none)
  and :class:`PublishedFiles` (each frame published as it is written: ``--shard``, Ray).
"""

from __future__ import annotations

import argparse
import contextlib
import shutil
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from tode.errors import InputError

if TYPE_CHECKING:
    from tode.data.capture import Intrinsics
    from tode.data.io import NonFinite
    from tode.deploy.completer import Completion
    from tode.deploy.loop import FrameFailure, SourceFrame
    from tode.deploy.outputs import OutputRecord

UINT16_MAX = np.iinfo(np.uint16).max
#: the "change" panel's colour range: this percentile of |completed - raw|, at least the floor
CHANGE_PERCENTILE = 99.0
CHANGE_FLOOR_M = 0.01
#: tiles of the visualisation are enlarged (nearest, integer factor) to at least this height
VIZ_MIN_TILE_HEIGHT = 240
#: and shrunk (area, integer factor) to at most this height: a 1280x720 capture's five
#: full-size tiles made a 6416x899 picture whose PNG encoding was the slowest step of
#: writing a frame (benchmarks/cold_start.py)
VIZ_MAX_TILE_HEIGHT = 480
#: the cap of a stream's per-frame picture (``tode live --out``): a quarter of the pixels
#: of VIZ_MAX_TILE_HEIGHT's for a 640x480 stream, whose five 480-row tiles took 130 ms of
#: CPU a frame to draw and encode (benchmarks/robots_throughput.py, ``--out DIR``)
VIZ_STREAM_TILE_HEIGHT = 240
#: the prefix of the folder inside ``--out`` where a publishing run writes each frame
#: before it moves the frame's files into place
PUBLISH_STAGE_PREFIX = ".tode-frame-"


@dataclass
class PairFiles:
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

    def read(self, pair: PairFiles, index: int = 0) -> SourceFrame:
        """The pair's arrays, each file decoded once
        (:func:`tode.data.capture.decode_capture`, depth in metres), as the loop's frame;
        InputError naming the file. Errors about its content (sizes, no valid depth) name
        its depth file."""
        from tode.data.capture import decode_capture
        from tode.deploy.loop import SourceFrame

        capture = decode_capture(pair.rgb, pair.depth, pair.mask, self.intrinsics,
                                 self.intrinsics_file or "", self.depth_scale, self.nonfinite)
        return SourceFrame(pair.name, pair.name, capture.rgb, capture.depth,
                           capture.depth_scale, capture.K, capture.mask, None, index,
                           str(pair.depth), pair)


class FilesSource:
    """The pairs ``pairs`` read by ``reader`` (:meth:`Reader.read`), in order; a pair that
    does not decode is a :class:`~tode.deploy.loop.FrameFailure`."""

    stage = "read"

    def __init__(self, pairs: list[PairFiles], reader: Reader) -> None:
        self.pairs = pairs
        self.reader = reader

    def __iter__(self) -> Iterator[SourceFrame | FrameFailure]:
        from tode.deploy.loop import FrameFailure

        for index, pair in enumerate(self.pairs):
            try:
                yield self.reader.read(pair, index)
            except InputError as err:
                yield FrameFailure(pair.name, pair.name, err)


def output_paths(out: Path, name: str, exr: bool, npy: bool, viz: bool, ply: bool,
                 mask: bool = False) -> dict[str, Path]:
    """The files of the frame ``name`` in the folder ``out``, by kind (``png``, and those
    asked for: ``mask``, ``exr``, ``npy``, ``viz``, ``ply``)."""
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


def visualisation(rgb: np.ndarray, completion: Completion,
                  max_tile_height: int = VIZ_MAX_TILE_HEIGHT) -> np.ndarray:
    """RGB | raw | completed | change panel (uint8 RGB) of the (H,W,3) uint8 ``rgb`` and
    its :class:`~tode.deploy.completer.Completion`, depth tiles on one colour scale; a
    model with a mask head adds a fifth tile, the (H,W) transparency probability in grey
    with the outline of the region where the ``auto`` policy uses the network (the grown
    and feathered mask, ``Completion.auto_weight`` > 0, worked out here where the policy
    did not, less the pixels where the policy's ``Completion.weight`` kept the raw
    depth). Tiles are at least VIZ_MIN_TILE_HEIGHT pixels tall and at most
    ``max_tile_height`` where an integer factor allows both (the least height wins: a
    360-row capture keeps its size under a cap of 240)."""
    from tode import viz
    from tode.deploy.policies import auto_weight

    raw, completed = completion.raw, completion.depth
    lo, hi = viz.depth_range([raw, completed])
    raw_valid = raw > 0 if completion.raw_valid is None else completion.raw_valid
    change = np.where(raw_valid, completed - raw, np.nan).astype(np.float32)
    finite = np.abs(change[np.isfinite(change)])
    vmax = max(CHANGE_FLOOR_M, float(np.percentile(finite, CHANGE_PERCENTILE))
               if finite.size else CHANGE_FLOOR_M)
    tiles = [rgb, viz.colorize(raw, lo, hi), viz.colorize(completed, lo, hi),
             viz.error_colorize(change, vmax)]
    titles = ["RGB", "raw (black = missing)", "completed", f"change, ±{vmax:.3g} m"]
    if completion.mask is not None:
        region = (auto_weight(completion.mask) if completion.auto_weight is None
                  else completion.auto_weight) > 0
        if completion.weight is not None:
            region &= completion.weight > 0
        tiles.append(viz.probability_colorize(completion.mask, region))
        titles.append("transparency 0-1; green: auto uses the network")
    height, width = rgb.shape[:2]
    factor = -(-VIZ_MIN_TILE_HEIGHT // height)  # ceil: small captures are enlarged
    # ceil: large ones shrunk, but never below the least height
    shrink = min(-(-height // max_tile_height), max(1, height // VIZ_MIN_TILE_HEIGHT))
    if factor > 1:
        tiles = [np.repeat(np.repeat(t, factor, axis=0), factor, axis=1) for t in tiles]
    elif shrink > 1:
        import cv2

        size = (max(1, width // shrink), max(1, height // shrink))
        tiles = [cv2.resize(t, size, interpolation=cv2.INTER_AREA) for t in tiles]
    return viz.panel(tiles, titles, colorbar=(lo, hi, "depth (m); change: red = farther"))


def write_exr(path: Path, depth: np.ndarray) -> None:
    """(H,W) metres as a float32 OpenEXR file (channel Z, ZIP), atomically."""
    import OpenEXR

    from tode.fileio import atomic_path

    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with atomic_path(path) as tmp, OpenEXR.File(header, {"Z": depth.astype(np.float32)}) as exr:
        exr.write(str(tmp))


def write_outputs(paths: dict[str, Path], rgb: np.ndarray, depth_scale: float,
                  completion: Completion, viz_tile_height: int = VIZ_MAX_TILE_HEIGHT) -> None:
    """Write one frame's outputs (``paths``, :func:`output_paths`) of its (H,W,3) uint8
    ``rgb`` and its completion, the depth PNG in ``depth_scale`` units per metre, the
    picture's tiles at most ``viz_tile_height`` pixels tall (:func:`visualisation`),
    atomically; if any fails, remove the ones already written.

    The visualisation is drawn and encoded in a second thread while the other files are
    written: its PNG encoding (zlib, which releases the GIL) was the largest stage of a
    cached ``tode complete`` (benchmarks/cold_start.py)."""
    from concurrent.futures import Future, ThreadPoolExecutor

    import cv2

    from tode.fileio import atomic_path
    from tode.geometry import write_ply
    from tode.viz import FAST_PNG_LEVEL, probability_grey, save_png

    def write_viz() -> None:
        save_png(paths["viz"], visualisation(rgb, completion, viz_tile_height),
                 FAST_PNG_LEVEL)

    depth = completion.depth
    written: list[Path] = []
    viz: Future[None] | None = None
    with ThreadPoolExecutor(max_workers=1) as pool:
        try:
            if "viz" in paths:
                viz = pool.submit(write_viz)
            units = np.clip(np.round(depth * depth_scale), 0, UINT16_MAX).astype(np.uint16)
            with atomic_path(paths["png"]) as tmp:
                if not cv2.imwrite(str(tmp), units):
                    raise OSError(f"{paths['png']}: cannot write the PNG")
            written.append(paths["png"])
            if "mask" in paths:
                save_png(paths["mask"], probability_grey(completion.mask), FAST_PNG_LEVEL)
                written.append(paths["mask"])
            if "exr" in paths:
                write_exr(paths["exr"], depth)
                written.append(paths["exr"])
            if "npy" in paths:
                with atomic_path(paths["npy"]) as tmp, open(tmp, "wb") as fh:
                    np.save(fh, depth.astype(np.float32))
                written.append(paths["npy"])
            if "ply" in paths:
                points, colors = completion.pointcloud(rgb)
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


def add_overwrite_argument(parser: argparse.ArgumentParser | argparse._ArgumentGroup
                           ) -> None:
    """``--overwrite``, of every command that writes per-frame files into a folder."""
    from tode.deploy.outputs import MANIFEST_NAME

    parser.add_argument("--overwrite", action="store_true",
                        help="replace the outputs an earlier run wrote into --out with other "
                        f"settings (only tode's own files, listed in its {MANIFEST_NAME} and "
                        "unchanged; without it such a run is refused, and frames written "
                        "with the same settings are skipped)")


@dataclass(frozen=True)
class FolderJob:
    """What every process completing frames of one ``tode complete`` run into ``out``
    needs besides the model: how frames are read, the settings digest recorded with each
    output (:func:`tode.deploy.model_options.run_settings`), the outputs asked for and the
    ``--on-error`` rule."""

    out: Path
    reader: Reader
    settings: str
    exr: bool
    npy: bool
    viz: bool
    ply: bool
    on_error: str

    def outputs(self, name: str, folder: Path, mask: bool = True) -> dict[str, Path]:
        """The output files of the frame ``name`` in ``folder``: the ones checked and
        recorded are the ones written (a point cloud where the intrinsics are known, every
        frame alike)."""
        return output_paths(folder, name, self.exr, self.npy, self.viz, self.ply, mask)


class StagedFiles:
    """The sink of a ``tode complete`` run that gives all of its outputs or none: every
    frame's files are written into a temporary folder beside ``job.out``
    (:func:`tode.fileio.staged_folder`), moved into ``job.out`` when the run closes it
    and recorded in ``record`` (saved); :meth:`discard` removes them."""

    stage = "files"

    def __init__(self, job: FolderJob, record: OutputRecord) -> None:
        from tode.fileio import staged_folder

        self.job, self.record = job, record
        self._stack = contextlib.ExitStack()
        self.folder = self._stack.enter_context(staged_folder(job.out))
        self.written: list[tuple[str, list[Path]]] = []

    def write(self, frame: SourceFrame, completion: Completion) -> None:
        """Write the frame's files into the staging folder."""
        paths = self.job.outputs(frame.name, self.folder, completion.mask is not None)
        write_outputs(paths, frame.rgb, frame.write_scale, completion)
        self.written.append((frame.name, [self.job.out / p.name for p in paths.values()]))

    def close(self) -> None:
        """Move the files into ``job.out`` and record them."""
        self._stack.close()
        for name, paths in self.written:
            self.record.add(name, paths, self.job.settings)
        self.record.save()

    def discard(self) -> None:
        """Remove the staging folder with every file in it (the folder is left as the
        failed block of :func:`~tode.fileio.staged_folder` leaves it)."""
        failed = InputError("the run failed")
        self._stack.__exit__(type(failed), failed, None)


class PublishedFiles:
    """The sink of a run that publishes each frame as soon as its files are written
    (:meth:`tode.deploy.outputs.OutputRecord.publish`: written whole into a temporary
    folder inside ``job.out``, recorded, renamed into place), so that several processes
    can write into one folder and a killed one leaves whole frames only."""

    stage = "files"

    def __init__(self, job: FolderJob, record: OutputRecord) -> None:
        self.job, self.record = job, record
        job.out.mkdir(parents=True, exist_ok=True)
        self.folder = Path(tempfile.mkdtemp(prefix=PUBLISH_STAGE_PREFIX, dir=job.out))

    def write(self, frame: SourceFrame, completion: Completion) -> None:
        """Write the frame's files and publish them."""
        paths = self.job.outputs(frame.name, self.folder, completion.mask is not None)
        write_outputs(paths, frame.rgb, frame.write_scale, completion)
        self.record.publish(frame.name, paths.values(), self.job.settings)

    def close(self) -> None:
        """Remove the temporary folder (every frame is published)."""
        shutil.rmtree(self.folder, ignore_errors=True)

    def discard(self) -> None:
        """Remove the temporary folder with a frame half written (the published stay)."""
        self.close()
