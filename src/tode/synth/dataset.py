"""Render a synthetic dataset in the TransCG layout: sharding, workers, resume.

Layout written (see docs/synth.md)::

    OUT/synth.json                              generation settings (guards reruns)
    OUT/metadata.json                           TransCG root metadata (+ generator block)
    OUT/camera_intrinsics/1-camIntrinsics-D435.npy   K (3x3 float64) at the rendered size
    OUT/scene<N>/metadata.json                  TransCG scene metadata (+ objects)
    OUT/scene<N>/<P>/rgb1.png depth1.png depth1-gt.png depth1-gt-mask.png depth1-gt-sn.png
    OUT/scene<N>/<P>/frame.json                 frame index, camera pose, seeds

Frame k (0-based) is view k % V of scene k // V (V = views per scene); scene ids on disk
are 1-based (``scene1`` is scene index 0). A frame's pixels depend only on (seed, k), a
scene's content only on (seed, scene index), so workers and shards never change content.
Every frame is written into a temporary folder and renamed into place, so a frame folder
either is complete or does not exist; reruns skip complete frames. The root metadata is
recomputed from what is on disk at the end of every run, under a file lock, so concurrent
shards cannot lose each other's scenes.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import multiprocessing
import os
import shutil
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from tode.errors import InputError
from tode.fileio import atomic_path, write_text_atomic
from tode.scale import RAY, check_executor, ray_map, then
from tode.synth import DEFAULT_SPP, profiles
from tode.synth import scene as scenes
from tode.synth.shapes import ALL_FAMILIES

#: smallest and largest image side accepted, pixels
MIN_SIZE = 16
MAX_SIZE = 8192
MAX_SPP = 65536
DEFAULT_VIEWS_PER_SCENE = 4
#: depth PNGs are uint16 millimetres (TransCG's D435 convention)
DEPTH_SCALE = 1000.0
UINT16_MAX = 65535
SETTINGS_FILE = "synth.json"
LOCK_FILE = ".metadata.lock"
INTRINSICS_FILE = Path("camera_intrinsics") / "1-camIntrinsics-D435.npy"
#: marks temporary frame folders (``.P.tmp-<pid>``); cleaned up by the shard owning the scene
TMP_MARK = ".tmp-"
FRAME_FILES = ("rgb1.png", "depth1.png", "depth1-gt.png", "depth1-gt-mask.png",
               "depth1-gt-sn.png", "frame.json")
#: uncompressed bytes per pixel of one frame's PNGs (3 + 2 + 2 + 1 + 3), for the space check
BYTES_PER_PIXEL = 11
#: how often a render worker checks that the run that started it is still alive, seconds
PARENT_POLL_S = 1.0
GENERATOR_NAME = "tode.synth"


def _check_int(name: str, value: Any, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise InputError(f"{name} must be an integer, got {value!r}")
    if not lo <= value <= hi:
        raise InputError(f"{name} must be between {lo} and {hi}, got {value}")
    return int(value)


def frames_of_scene(scene_index: int, frames: int, views: int) -> range:
    """Global frame indices of a scene (the last scene may have fewer views)."""
    return range(scene_index * views, min((scene_index + 1) * views, frames))


#: validation scenes (split ``val``): train scenes whose index is VAL_PHASE modulo
#: VAL_PERIOD (one in 15 train scenes); ``fit`` is the train scenes without them
VAL_PERIOD = 25
VAL_PHASE = 4
DEFAULT_SENSOR = "heuristic"


def _settings(width: int, height: int, spp: int, seed: int, views: int,
              sensor: str) -> dict[str, Any]:
    from tode import __version__
    from tode.synth.render import RENDERER_VERSION

    settings = {"generator": GENERATOR_NAME, "tode_version": __version__,
                "renderer_version": RENDERER_VERSION, "seed": seed,
                "width": width, "height": height, "spp": spp, "views_per_scene": views,
                "fov_x_deg": scenes.FOV_X_DEG, "sensor": profiles.describe(sensor)}
    return json.loads(json.dumps(settings))  # tuples -> lists, as read back from disk


#: the settings a resumed run must share with the dataset on disk: a renderer version of
#: its own would add frames of another kind to it (a set made before the version was
#: recorded has none, and is resumed only by the code that made it)
_COMPARED = ("generator", "renderer_version", "seed", "width", "height", "spp",
             "views_per_scene", "sensor")


def _prepare_folder(out: Path, settings: dict[str, Any]) -> None:
    """Create ``out`` or check it holds a dataset made with the same settings."""
    if out.exists() and not out.is_dir():
        raise InputError(f"{out}: exists and is not a folder")
    marker = out / SETTINGS_FILE
    if out.is_dir() and any(out.iterdir()):
        if not marker.is_file():
            raise InputError(f"{out}: folder is not empty and holds no tode synth dataset "
                             f"(no {SETTINGS_FILE}); choose an empty or new folder")
        try:
            old = json.loads(marker.read_text())
        except (OSError, ValueError) as err:
            raise InputError(f"{marker}: unreadable settings ({err})") from None
        differ = [k for k in _COMPARED if old.get(k) != settings.get(k)]
        if differ:
            k = differ[0]
            was = "other sensor parameters" if k == "sensor" else f"{k}={old.get(k)!r}"
            raise InputError(f"{out}: dataset was made with {was}, not {k}={settings.get(k)!r}"
                             "; use the same settings or another folder"
                             if k != "sensor" else f"{out}: dataset was made with {was}")
        return
    out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(marker, json.dumps(settings, indent=2))


def _frame_dir(out: Path, frame: int, views: int) -> Path:
    return out / f"scene{frame // views + 1}" / str(frame % views)


def _write_png(path: Path, image: np.ndarray) -> None:
    import cv2

    if not cv2.imwrite(str(path), image):
        raise OSError(errno.EIO, "could not write PNG", str(path))


def encode_normals(normals: np.ndarray) -> np.ndarray:
    """Camera-frame unit normals (H,W,3) -> uint8 RGB (n + 1) / 2 * 255 (x, y, z)."""
    return np.round((np.clip(normals, -1, 1) + 1) * 0.5 * 255).astype(np.uint8)


def decode_normals(rgb: np.ndarray) -> np.ndarray:
    """Inverse of ``encode_normals`` (unit length restored), float32 (H,W,3)."""
    n = rgb.astype(np.float32) / 255 * 2 - 1
    return n / np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-6)


def depth_to_png(depth_m: np.ndarray) -> np.ndarray:
    """Metres -> uint16 millimetres (0 stays 0 = missing; clipped at 65.535 m)."""
    return np.clip(np.round(depth_m * DEPTH_SCALE), 0, UINT16_MAX).astype(np.uint16)


def _write_frame(out: Path, frame: int, views: int, files: dict[str, Any]) -> None:
    """Write one frame's files into a temporary folder and rename it into place."""
    import cv2

    final = _frame_dir(out, frame, views)
    tmp = final.parent / f".{final.name}{TMP_MARK}{os.getpid()}"
    try:
        tmp.mkdir(parents=True, exist_ok=False)
        _write_png(tmp / "rgb1.png", cv2.cvtColor(files["rgb"], cv2.COLOR_RGB2BGR))
        _write_png(tmp / "depth1.png", depth_to_png(files["raw"]))
        _write_png(tmp / "depth1-gt.png", depth_to_png(files["gt"]))
        _write_png(tmp / "depth1-gt-mask.png", files["mask"].astype(np.uint8))
        _write_png(tmp / "depth1-gt-sn.png",
                   cv2.cvtColor(encode_normals(files["normals"]), cv2.COLOR_RGB2BGR))
        (tmp / "frame.json").write_text(json.dumps(files["meta"], indent=2))
        os.rename(tmp, final)
    except OSError as err:
        shutil.rmtree(tmp, ignore_errors=True)
        _raise_disk_error(final, err)
        if err.errno in (errno.ENOTEMPTY, errno.EEXIST) and final.is_dir():
            raise InputError(f"{final}: written by another process while this one rendered "
                             "it; is a second tode synth writing into the same folder?"
                             ) from None
        raise


def _raise_disk_error(path: Path, err: OSError) -> None:
    """Turn a full disk into a one-line InputError (other OS errors pass through)."""
    if err.errno in (errno.ENOSPC, errno.EDQUOT):
        raise InputError(f"{path}: no space left on device; frames already written are "
                         "intact, free space and rerun to continue") from None


def _scene_metadata(spec: scenes.SceneSpec, views_done: list[int], seed: int,
                    profile: str) -> dict:
    # TransCG's model list: the transparent objects' families (empty in a scene without
    # glass); a liquid or glass lid is part of its vessel, not a model of its own
    glass = [o for o in spec.objects if o.transparent and o.part_of is None]
    return {"type": spec.kind, "split": "train" if spec.split == "train" else "test",
            "sensor": profile,
            "D435_valid_perspective_list": sorted(views_done), "L515_valid_perspective_list": [],
            "model_list": [ALL_FAMILIES.index(o.family) for o in glass],
            "tode_split": spec.split, "scene_index": spec.index, "seed": seed,
            **spec.describe()}


def _views_on_disk(scene_dir: Path) -> list[int]:
    if not scene_dir.is_dir():
        return []
    return sorted(int(p.name) for p in scene_dir.iterdir() if p.is_dir() and p.name.isdigit())


def _write_scene_metadata(scene_dir: Path, spec: scenes.SceneSpec, seed: int,
                          profile: str) -> None:
    try:
        write_text_atomic(scene_dir / "metadata.json", json.dumps(
            _scene_metadata(spec, _views_on_disk(scene_dir), seed, profile), indent=2))
    except OSError as err:
        _raise_disk_error(scene_dir / "metadata.json", err)
        raise


def _scene_metadata_stale(scene_dir: Path) -> bool:
    try:
        meta = json.loads((scene_dir / "metadata.json").read_text())
    except (OSError, ValueError):
        return True
    return meta.get("D435_valid_perspective_list") != _views_on_disk(scene_dir)


def _render_scene(task: tuple[Path, int, list[int], dict[str, Any]],
                  on_frame: Callable[[], None] | None = None) -> list[float]:
    """Render the pending frames of one scene; returns seconds per frame."""
    out, scene_index, todo, settings = task
    from tode.synth import render

    w, h, spp, seed = settings["width"], settings["height"], settings["spp"], settings["seed"]
    views = settings["views_per_scene"]
    sensor = settings["sensor"].get("profile", DEFAULT_SENSOR)
    profile = profiles.profile_of_scene(sensor, seed, scene_index)
    spec = scenes.sample_scene(seed, scene_index)
    scene_dir = out / f"scene{scene_index + 1}"
    if scene_dir.is_dir():
        for stale in scene_dir.glob(f".*{TMP_MARK}*"):
            shutil.rmtree(stale, ignore_errors=True)
    if not todo:  # frames all on disk, only the scene metadata is stale (a crashed run)
        _write_scene_metadata(scene_dir, spec, seed, profile)
        return []
    K = scenes.intrinsics(w, h)
    renderer = render.SceneRenderer(spec, w, h, specular=profiles.needs_specular(profile))
    times = []
    for frame in todo:
        t0 = time.perf_counter()
        view = scenes.sample_view(seed, spec, frame)
        render_seed = scenes.render_seed(seed, frame)
        res = renderer.render(view, spp, render_seed)
        raw = profiles.simulate(profile, renderer, view, res, K, render_seed,
                                scenes.sensor_rng(seed, frame))
        meta = {"frame": frame, "scene": scene_index + 1, "perspective": frame % views,
                "seed": seed, "sensor": profile, "camera_origin_m": view.origin.tolist(),
                "camera_target_m": view.target.tolist(),
                "world_to_camera": view.world_to_camera().tolist(),
                "transparent_objects": [o.name for o in spec.objects if o.transparent]}
        _write_frame(out, frame, views, {"rgb": res.rgb, "raw": raw, "gt": res.depth,
                                         "mask": res.instance > 0, "normals": res.normals,
                                         "meta": meta})
        _write_scene_metadata(scene_dir, spec, seed, profile)
        times.append(time.perf_counter() - t0)
        if on_frame is not None:
            on_frame()
    return times


def exit_with_parent(parent: int | None = None, poll_s: float = PARENT_POLL_S
                     ) -> threading.Thread:
    """Start a daemon thread that ends this process (exit code 1) once process ``parent``
    (default: the one that started this process) is no longer its parent, checked every
    ``poll_s`` seconds: a render worker of a run stopped by SIGTERM (a job scheduler's time
    limit, ``kill``) would otherwise finish its scene into the folder, where a rerun may
    already be writing the same frames."""
    if parent is None:
        started_by = multiprocessing.parent_process()
        parent = started_by.pid if started_by is not None else os.getppid()

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(poll_s)
        os._exit(1)

    thread = threading.Thread(target=watch, name="exit-with-parent", daemon=True)
    thread.start()
    return thread


def _worker_init() -> None:
    from tode.synth import render

    exit_with_parent()
    render.ensure_variant()
    render.set_single_thread()


@contextlib.contextmanager
def _single_thread_here() -> Iterator[None]:
    """Render on the calling thread only, restoring Dr.Jit's thread count afterwards."""
    import drjit as dr

    from tode.synth import render

    render.ensure_variant()
    before = dr.thread_count()
    dr.set_thread_count(1)
    try:
        yield
    finally:
        dr.set_thread_count(before)


def index_dataset(out_dir: str | os.PathLike[str]) -> dict[str, Any]:
    """Recompute and atomically write the root ``metadata.json`` from the scenes on disk.

    Holds an exclusive lock on ``OUT/.metadata.lock`` while scanning and writing, so the
    last shard to finish always writes a complete index. Returns the metadata.
    """
    out = Path(out_dir)
    settings = json.loads((out / SETTINGS_FILE).read_text())
    views = settings["views_per_scene"]
    with open(out / LOCK_FILE, "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            splits: dict[str, list[int]] = {s: [] for s in scenes.SPLITS}
            samples = {s: 0 for s in scenes.SPLITS}
            extra: dict[str, list[int]] = {"fit": [], "val": []}
            for scene_dir in out.glob("scene*"):
                meta_path = scene_dir / "metadata.json"
                if not scene_dir.name[5:].isdigit() or not meta_path.is_file():
                    continue
                meta = json.loads(meta_path.read_text())
                done = _views_on_disk(scene_dir)
                if not done:
                    continue
                split = meta["tode_split"]
                scene_id = int(scene_dir.name[5:])
                splits[split].append(scene_id)
                samples[split] += len(done)
                own = split
                if split == "train":
                    own = "val" if (scene_id - 1) % VAL_PERIOD == VAL_PHASE else "fit"
                    extra[own].append(scene_id)
                # per-profile splits (test_novel_l515, ...) where the sensor was drawn
                if settings["sensor"].get("profile") == profiles.MIX:
                    extra.setdefault(f"{own}_{meta['sensor']}", []).append(scene_id)
            for ids in (*splits.values(), *extra.values()):
                ids.sort()
            test = sorted(splits["test_known"] + splits["test_novel"])
            metadata = {
                "total_scenes": sum(len(v) for v in splits.values()),
                "perspective_num": views, "train": splits["train"], "test": test,
                "train_samples": samples["train"],
                "test_samples": samples["test_known"] + samples["test_novel"],
                "test_known": splits["test_known"], "test_novel": splits["test_novel"],
                "samples": samples, **dict(sorted(extra.items())), "generator": settings}
            write_text_atomic(out / "metadata.json", json.dumps(metadata, indent=2))
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
    return metadata


def render_dataset(out_dir: str | os.PathLike[str], *, frames: int, width: int = 320,
                   height: int = 240, spp: int = DEFAULT_SPP, seed: int = 0, workers: int = 1,
                   shard: tuple[int, int] = (0, 1),
                   views_per_scene: int = DEFAULT_VIEWS_PER_SCENE,
                   sensor: str = DEFAULT_SENSOR, progress: bool = True,
                   executor: str = "local") -> dict[str, Any]:
    """Render ``frames`` frames (or this shard's share of them) into ``out_dir``.

    Args:
        out_dir: dataset root (created; or an existing dataset with the same settings).
        frames: total frames of the dataset (all shards together).
        width, height: image size in pixels. spp: samples per pixel of the colour image.
        seed: dataset seed. workers: processes rendering in parallel (one core each).
        shard: (i, n): render only scenes whose index s has s % n == i (0 <= i < n).
        views_per_scene: camera views per scene.
        sensor: the depth-sensor profile (:data:`tode.synth.profiles.SENSOR_CHOICES`;
            ``mix`` draws one per scene).
        progress: show a tqdm progress bar.
        executor: "local" (``workers`` processes here) or "ray" (one Ray actor per CPU of
            the cluster :func:`tode.scale.connect` reaches, ``workers`` unused; the same
            files: a frame depends only on (seed, k)).

    Returns:
        Summary: ``frames_rendered``, ``frames_skipped``, ``frames_in_shard``, ``seconds``,
        ``seconds_per_frame`` (of this run's frames, per worker), ``scenes``,
        ``samples`` (frames on disk per split) and ``out_dir``.

    Raises:
        InputError: bad sizes or counts, a folder holding something else or a dataset made
        with other settings, a full disk (frames already written stay intact).
    """
    frames = _check_int("frames", frames, 1, 10 ** 9)
    width = _check_int("width", width, MIN_SIZE, MAX_SIZE)
    height = _check_int("height", height, MIN_SIZE, MAX_SIZE)
    spp = _check_int("spp", spp, 1, MAX_SPP)
    seed = _check_int("seed", seed, 0, 2 ** 63 - 1)
    workers = _check_int("workers", workers, 1, 4096)
    executor = check_executor(executor)
    views = _check_int("views_per_scene", views_per_scene, 1, 100000)
    if len(shard) != 2:
        raise InputError(f"shard must be (index, count), got {shard!r}")
    count = _check_int("shard count", shard[1], 1, 10 ** 6)
    index = _check_int("shard index", shard[0], 0, count - 1)
    out = Path(out_dir)
    try:
        profiles.check_sensor(sensor)
    except ValueError as err:
        raise InputError(str(err)) from None
    settings = _settings(width, height, spp, seed, views, sensor)
    _prepare_folder(out, settings)
    K = scenes.intrinsics(width, height)
    if not (out / INTRINSICS_FILE).is_file():
        (out / INTRINSICS_FILE).parent.mkdir(exist_ok=True)
        with atomic_path(out / INTRINSICS_FILE) as tmp:
            np.save(tmp, K)

    n_scenes = (frames + views - 1) // views
    tasks, in_shard = [], 0
    for s in range(index, n_scenes, count):
        frames_s = frames_of_scene(s, frames, views)
        in_shard += len(frames_s)
        done = set(_views_on_disk(out / f"scene{s + 1}"))
        todo = [k for k in frames_s if k % views not in done]
        if todo or (done and _scene_metadata_stale(out / f"scene{s + 1}")):
            tasks.append((out, s, todo, settings))
    pending = sum(len(t[2]) for t in tasks)
    need = width * height * BYTES_PER_PIXEL * min(pending, views)
    if pending and shutil.disk_usage(out).free < need:
        raise InputError(f"{out}: not enough free disk space for even one scene "
                         f"({need / 1e6:.1f} MB needed)")

    from tqdm import tqdm

    t0 = time.perf_counter()
    times: list[float] = []
    with tqdm(total=pending, unit="frame", desc="synth", disable=not progress,
              dynamic_ncols=True) as bar:
        if executor == RAY:
            for t in ray_map(then, (_worker_init, _render_scene), tasks, progress=False):
                times += t
                bar.update(len(t))
        elif workers == 1 or len(tasks) <= 1:
            with _single_thread_here():
                for task in tasks:
                    times += _render_scene(task, on_frame=lambda: bar.update(1))
        else:
            ctx = multiprocessing.get_context("spawn")
            with ctx.Pool(min(workers, len(tasks)), initializer=_worker_init) as pool:
                for t in pool.imap_unordered(_render_scene, tasks):
                    times += t
                    bar.update(len(t))
    seconds = time.perf_counter() - t0
    metadata = index_dataset(out)
    return {"out_dir": str(out), "frames_rendered": len(times),
            "frames_skipped": in_shard - pending, "frames_in_shard": in_shard,
            "seconds": seconds,
            "seconds_per_frame": float(np.mean(times)) if times else 0.0,
            "scenes": metadata["total_scenes"], "samples": metadata["samples"]}
