"""Writers of tiny datasets in exactly the public on-disk formats (datasets.md).

Each writer returns the arrays it wrote (as the reader should give them back: RGB uint8,
depth float32 metres, bool masks, float64 K), so tests compare against values computed
independently of the readers.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import cv2
import h5py
import numpy as np
import OpenEXR

SIZE = (64, 48)  # (width, height)


def write_exr(path: Path, depth: np.ndarray, layout: str = "RGB") -> np.ndarray:
    """Half-float EXR of ``depth`` (H,W): one "RGB" (H,W,3) layer (ClearGrasp files),
    separate "R","G","B" channels (older files) or a single "Y"/"Z" channel. Returns the
    depth as float16 rounding leaves it (float32)."""
    half = depth.astype(np.float16)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    if layout == "RGB":
        channels = {"RGB": np.stack([half, half, half], axis=-1)}
    elif layout == "separate":
        channels = {"R": half, "G": half.copy(), "B": half.copy()}
    else:
        channels = {layout: half}
    path.parent.mkdir(parents=True, exist_ok=True)
    OpenEXR.File(header, channels).write(str(path))
    return half.astype(np.float32)


def write_rgb(path: Path, rgb: np.ndarray) -> None:
    """Write RGB (H,W,3) uint8 as PNG/JPEG (OpenCV stores BGR)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    params = [cv2.IMWRITE_JPEG_QUALITY, 100] if path.suffix == ".jpg" else []
    assert cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), params)


def write_png(path: Path, image: np.ndarray) -> None:
    """Write a grey uint8/uint16 PNG unchanged."""
    path.parent.mkdir(parents=True, exist_ok=True)
    assert cv2.imwrite(str(path), image)


def scene(rng: np.random.Generator, size: tuple[int, int] = SIZE, near: float = 0.5,
          far: float = 1.5) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A random frame: RGB uint8 (H,W,3), a depth ramp in metres (H,W), and an object mask
    (a rectangle) (H,W) bool."""
    width, height = size
    rgb = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
    ramp = np.linspace(near, far, width, dtype=np.float32)[None, :].repeat(height, 0)
    depth = ramp + rng.uniform(0, 0.05, (height, width)).astype(np.float32)
    mask = np.zeros((height, width), dtype=bool)
    top, left = int(rng.integers(0, height // 2)), int(rng.integers(0, width // 2))
    mask[top:top + height // 3, left:left + width // 3] = True
    return rgb, depth, mask


def write_cleargrasp_synthetic(root: Path, objects: tuple[str, ...] = ("cup", "flask"),
                               frames: int = 2, size: tuple[int, int] = SIZE,
                               fov: tuple[float, float] | None = (1.0, 0.6), seed: int = 0,
                               layout: str = "RGB") -> dict[str, dict[str, Any]]:
    """ClearGrasp synthetic object folders ``<object>-train/``; returns
    {"<object>-train/<prefix>": expectations}. The RGB is a real JPEG (quality 100), so the
    expectations hold it as decoded."""
    rng = np.random.default_rng(seed)
    expected: dict[str, dict[str, Any]] = {}
    for obj in objects:
        folder = root / f"{obj}-train"
        for i in range(frames):
            prefix = f"{i:09d}"
            rgb, depth, mask = scene(rng, size)
            depth[0, 0] = 0.0  # background sky: no depth
            rgb_path = folder / "rgb-imgs" / f"{prefix}-rgb.jpg"
            write_rgb(rgb_path, rgb)
            decoded = cv2.cvtColor(cv2.imread(str(rgb_path)), cv2.COLOR_BGR2RGB)
            gt = write_exr(folder / "depth-imgs-rectified" / f"{prefix}-depth-rectified.exr",
                           depth, layout)
            write_png(folder / "segmentation-masks" / f"{prefix}-segmentation-mask.png",
                      mask.astype(np.uint8) * 255)
            meta: dict[str, Any] = {"variants": {}}
            if fov is not None:
                meta["camera"] = {"field_of_view": {"x_axis_rads": fov[0],
                                                    "y_axis_rads": fov[1]}}
            json_path = folder / "json-files" / f"{prefix}-masks.json"
            json_path.parent.mkdir(parents=True, exist_ok=True)
            json_path.write_text(json.dumps(meta))
            expected[f"{folder.name}/{prefix}"] = {"rgb": decoded, "depth_gt": gt, "mask": mask}
    return expected


CLEARGRASP_YAML = """# camera intrinsics of the capture
camera_name: {name}   # the RealSense model
xres: {xres}   # width in pixels
yres: {yres}   # height in pixels
fx: {fx}   # focal length, pixels
fy: {fy}
cx: {cx}   # principal point
cy: {cy}
"""


def write_cleargrasp_real(root: Path, cameras: tuple[str, ...] = ("d415", "d435"),
                          frames: int = 2, size: tuple[int, int] = SIZE,
                          yaml_size: tuple[int, int] | None = None, seed: int = 1
                          ) -> dict[str, dict[str, Any]]:
    """A ClearGrasp real split folder (``<camera>/`` with the five files per frame and a
    commented camera_intrinsics.yaml stating ``yaml_size``, default the stored size, and
    K = fx fy 921, cx 642, cy 359 scaled to it from 1280x720). GT holds NaN where
    the sensor had nothing. Returns {"<camera>/<prefix>": expectations}."""
    rng = np.random.default_rng(seed)
    yaml_size = yaml_size or size
    sx, sy = yaml_size[0] / 1280, yaml_size[1] / 720
    K_yaml = np.array([[921 * sx, 0, 642 * sx], [0, 921 * sy, 359 * sy], [0, 0, 1]])
    expected: dict[str, dict[str, Any]] = {}
    for camera in cameras:
        folder = root / camera
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "camera_intrinsics.yaml").write_text(CLEARGRASP_YAML.format(
            name=camera.upper(), xres=yaml_size[0], yres=yaml_size[1], fx=K_yaml[0, 0],
            fy=K_yaml[1, 1], cx=K_yaml[0, 2], cy=K_yaml[1, 2]))
        for i in range(frames):
            prefix = f"{i:09d}"
            rgb, depth_gt, mask = scene(rng, size)
            raw = depth_gt.copy()
            raw[mask] = 0.0
            gt_nan = depth_gt.copy()
            gt_nan[1, :5] = np.nan
            write_rgb(folder / f"{prefix}-transparent-rgb-img.jpg", rgb)
            write_rgb(folder / f"{prefix}-opaque-rgb-img.jpg", rgb)
            raw_written = write_exr(folder / f"{prefix}-transparent-depth-img.exr", raw)
            gt_written = write_exr(folder / f"{prefix}-opaque-depth-img.exr", gt_nan)
            write_exr(folder / f"{prefix}-normals.exr", np.zeros_like(raw))
            write_png(folder / f"{prefix}-mask.png", mask.astype(np.uint8) * 255)
            decoded = cv2.cvtColor(cv2.imread(str(folder / f"{prefix}-transparent-rgb-img.jpg")),
                                   cv2.COLOR_BGR2RGB)
            expected[f"{camera}/{prefix}"] = {
                "rgb": decoded, "depth": raw_written,
                "depth_gt": np.nan_to_num(gt_written, nan=0.0), "mask": mask,
                "K_yaml": K_yaml, "yaml_size": yaml_size}
    return expected


def write_omniverse(root: Path, files: int = 10, size: tuple[int, int] = SIZE,
                    folders: int = 2, seed: int = 2, focal: float = 20.0,
                    apertures: tuple[float, float] = (20.955, 15.2908)
                    ) -> dict[str, dict[str, Any]]:
    """``<root>/<date-folder>/*.h5`` files with the OOD keys; the disparity is 0.01 / depth
    and semantic class 2 marks the transparent pixels; instance channel 0 is the floor
    (whole image), then one transparent and two opaque objects. Returns
    {"<folder>/<stem>": expectations}."""
    rng = np.random.default_rng(seed)
    width, height = size
    expected: dict[str, dict[str, Any]] = {}
    for n in range(files):
        folder = root / f"2021-0{n % folders + 1}-01"
        folder.mkdir(parents=True, exist_ok=True)
        rgb, depth, mask = scene(rng, size)
        disparity = (0.01 / depth).astype(np.float32)
        semantic = np.zeros((4, height, width), dtype=np.uint8)
        semantic[2] = mask
        semantic[0] = ~mask
        instances = np.zeros((4, height, width), dtype=np.uint8)
        instances[0] = 1
        instances[1] = mask
        instances[2, -8:, :8] = 1
        instances[3, :6, -10:] = 1
        path = folder / f"frame_{n:03d}.h5"
        with h5py.File(path, "w") as h5:
            h5["rgb_glass"] = rgb
            h5["depth"] = disparity
            h5["instance_seg"] = instances
            h5["semantic_seg"] = semantic
            camera = h5.create_group("camera")
            camera["pose"] = np.eye(4)
            camera["focal_length"] = np.float32(focal)
            camera["horizontal_aperture"] = np.float32(apertures[0])
            camera["vertical_aperture"] = np.float32(apertures[1])
        depth_expected = (0.01 / (disparity.astype(np.float64) + 1e-8)).astype(np.float32)
        K = np.array([[np.float32(focal) / np.float32(apertures[0]) * width, 0, width // 2],
                      [0, np.float32(focal) / np.float32(apertures[1]) * height, height // 2],
                      [0, 0, 1]])
        expected[f"{folder.name}/{path.stem}"] = {"rgb": rgb, "depth_gt": depth_expected,
                                                  "mask": mask, "K": K,
                                                  "opaque": instances[2:] > 0}
    return expected


TRANSCG_K = {1: np.array([[927.17, 0, 651.32], [0, 927.37, 349.62], [0, 0, 1]]),
             2: np.array([[902.403, 0, 650.961], [0, 902.803, 365.441], [0, 0, 1]])}
TRANSCG_SCALE = {1: 1000.0, 2: 4000.0}


def write_transcg(root: Path, size: tuple[int, int] = SIZE,
                  scenes: dict[int, str] | None = None,
                  splits: dict[str, list[int]] | None = None, perspectives: int = 2,
                  seed: int = 3) -> dict[str, dict[str, Any]]:
    """A TransCG root: metadata.json, camera_intrinsics/*.npy (K for ``size``: the
    collector's 1280x720 K scaled), scene{N}/metadata.json and per perspective and camera
    rgb{c}.png, depth{c}.png, depth{c}-gt.png (GT = min(object, raw); raw holes stay 0),
    depth{c}-gt-mask.png (0/1). Returns {"scene{N}/{p}/{c}": expectations}."""
    rng = np.random.default_rng(seed)
    scenes = scenes or {1: "cluttered", 2: "isolated", 3: "cluttered"}
    splits = splits or {"train": [1, 2], "test": [3]}
    width, height = size
    sx, sy = width / 1280, height / 720
    (root / "camera_intrinsics").mkdir(parents=True, exist_ok=True)
    K_stored = {}
    for c, model in ((1, "D435"), (2, "L515")):
        K = TRANSCG_K[c].copy()
        K[0] *= sx
        K[1] *= sy
        K[2] = [0, 0, 1]
        K_stored[c] = K
        np.save(root / "camera_intrinsics" / f"{c}-camIntrinsics-{model}.npy", K)
    metadata: dict[str, Any] = {"total_scenes": len(scenes), "perspective_num": perspectives,
                                **splits}
    metadata["train_samples"] = metadata["test_samples"] = 0
    (root / "metadata.json").write_text(json.dumps(metadata))
    expected: dict[str, dict[str, Any]] = {}
    for scene_id, scene_type in scenes.items():
        scene_dir = root / f"scene{scene_id}"
        scene_dir.mkdir(parents=True, exist_ok=True)
        ids = list(range(perspectives))
        (scene_dir / "metadata.json").write_text(json.dumps({
            "type": scene_type, "split": "train", "D435_valid_perspective_list": ids,
            "L515_valid_perspective_list": ids[::-1], "model_list": [0, 3]}))
        for p in ids:
            for c in (1, 2):
                rgb, depth, mask = scene(rng, size)
                raw_units = np.round(depth * TRANSCG_SCALE[c]).astype(np.uint16)
                raw_units[0, :4] = 0  # sensor holes
                object_units = raw_units.astype(np.int64) - 30
                gt_units = np.where(mask, np.minimum(object_units, raw_units), raw_units)
                gt_units = gt_units.astype(np.uint16)
                folder = scene_dir / str(p)
                write_rgb(folder / f"rgb{c}.png", rgb)
                write_png(folder / f"depth{c}.png", raw_units)
                write_png(folder / f"depth{c}-gt.png", gt_units)
                write_png(folder / f"depth{c}-gt-mask.png", mask.astype(np.uint8))
                expected[f"scene{scene_id}/{p}/{c}"] = {
                    "rgb": rgb, "depth": raw_units.astype(np.float32) / TRANSCG_SCALE[c],
                    "depth_gt": gt_units.astype(np.float32) / TRANSCG_SCALE[c],
                    "mask": mask, "K": K_stored[c], "type": scene_type}
    return expected


def write_folder(root: Path, frames: int = 3, size: tuple[int, int] = SIZE,
                 rgb_pattern: str = "color/{id}.png", depth_pattern: str = "depth/{id}.png",
                 depth_scale: float = 1000.0, intrinsics: str | None = "intrinsics.json",
                 seed: int = 4) -> dict[str, dict[str, Any]]:
    """Own-capture folder: colour + uint16 depth by pattern, ``intrinsics.json`` with
    fx, fy, ppx, ppy, width, height (RealSense naming). Returns {id: expectations}."""
    rng = np.random.default_rng(seed)
    K = np.array([[50.0, 0, 31.5], [0, 51.0, 23.5], [0, 0, 1]])
    if intrinsics is not None:
        (root / intrinsics).parent.mkdir(parents=True, exist_ok=True)
        (root / intrinsics).write_text(json.dumps({
            "width": size[0], "height": size[1], "fx": K[0, 0], "fy": K[1, 1],
            "ppx": K[0, 2], "ppy": K[1, 2], "model": "brown_conrady"}))
    expected: dict[str, dict[str, Any]] = {}
    for i in range(frames):
        frame_id = f"{i:06d}"
        rgb, depth, mask = scene(rng, size)
        units = np.round(depth * depth_scale).astype(np.uint16)
        write_rgb(root / rgb_pattern.replace("{id}", frame_id), rgb)
        write_png(root / depth_pattern.replace("{id}", frame_id), units)
        expected[frame_id] = {"rgb": rgb, "depth": units.astype(np.float32) / depth_scale,
                              "mask": mask, "K": K}
    return expected


def write_random_pairs(root: Path, frames: int, size: tuple[int, int]) -> Path:
    """``root/color/{i}.png`` (random uint8 RGB) + ``root/depth/{i}.png`` (random uint16
    millimetres, 0.4-1.2 m) for i < ``frames``, each frame from its own seed ``i``, at
    ``size`` (width, height); no intrinsics. Returns ``root``."""
    width, height = size
    for name in ("color", "depth"):
        (root / name).mkdir(parents=True)
    for i in range(frames):
        rng = np.random.default_rng(i)
        cv2.imwrite(str(root / "color" / f"{i}.png"),
                    rng.integers(0, 256, (height, width, 3), dtype=np.uint8))
        cv2.imwrite(str(root / "depth" / f"{i}.png"),
                    rng.integers(400, 1200, (height, width)).astype(np.uint16))
    return root
