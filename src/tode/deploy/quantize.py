"""INT8: post-training quantization of an ONNX export, run by the ``int8`` precision of
the onnxruntime and openvino engines (:mod:`tode.deploy.runners`), by one of two methods,
which the checkpoint's calibration file names (:func:`calibration_method`):

- ``onnxruntime`` (:data:`METHOD_ONNXRUNTIME`): ONNX Runtime's quantizer
  (``onnxruntime.quantization.quantize_static``, QDQ format) on the decoder's first three
  stages, from the ranges of the calibration file; described below.
- ``nncf`` (:data:`METHOD_NNCF`): the whole network but the layers listed in
  :data:`tode.deploy.nncf_int8.NNCF_FLOAT_PREFIXES`, with NNCF's transformer model type
  (SmoothQuant, LayerNorm and Softmax in float; :mod:`tode.deploy.nncf_int8`); the
  calibration file is then a QDQ record (:mod:`tode.deploy.qdq_record`) from which the
  quantized graph is rebuilt with onnx and numpy alone. NNCF itself (the ``int8`` extra)
  is needed only to calibrate.

Both write QDQ files, which run in both engines (OpenVINO executes a QDQ ONNX file's
quantized operators in int8).

The ``onnxruntime`` method: what is quantized (:func:`float_nodes` keeps the rest in
float), chosen by what the bundled model loses on the novel-shape synthetic split (a
split that also reports accuracy; ``benchmarks/int8.py`` judges both methods on the
validation splits, :mod:`tode.deploy.validation`):

- int8: the convolutions of the decoder's first three upsampling stages (``up1``-``up3``);
  weights per output channel, signed, activations unsigned, ranges by min/max over the
  calibration frames.
- float: the Swin encoder (every matrix product: quantizing its linear layers, with or
  without the attention products, moved the masked RMSE by +23% on 200 frames of
  ``data/mix160``'s test_novel split), the patch embedding that reads the raw colour and
  depth, the last upsampling stage (``up4``, at the output's resolution) and the final
  head that turns features into metres: with ``up4`` quantized as well the RMSE moved by
  +3.0% and delta 1.05 by -2.2 points (120 frames), without it +0.13% and -0.09 points;
  the transparency head of a model with ``mask_head`` (its probability is thresholded, and
  its quantization was never measured).

The calibration (each quantized tensor's range, or the NNCF record) is computed once from
frames of a ``tode synth`` set's ``fit`` split (:func:`compute_int8_calibration`,
:func:`tode.deploy.nncf_int8.compute_nncf_calibration`, ``python -m tode.deploy.quantize``,
:mod:`tode.deploy.cli_quantize`) and kept beside the checkpoint as
``<stem>.int8-calibration.json`` (:func:`calibration_path`; the bundled models ship
theirs), so that quantizing at run time needs no data: the first int8 run of a checkpoint
quantizes its export and keeps the result in the cache folder.
"""

from __future__ import annotations

import contextlib
import json
import sys
import tempfile
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from tode.deploy.onnx_format import META_PRECISION, ONNX_INPUTS
from tode.errors import InputError

#: beside a checkpoint ``x.safetensors``: ``x.int8-calibration.json``
CALIBRATION_SUFFIX = ".int8-calibration.json"
#: the quantization methods (what a calibration file holds, :func:`calibration_method`)
METHOD_ONNXRUNTIME = "onnxruntime"
METHOD_NNCF = "nncf"
METHODS = (METHOD_ONNXRUNTIME, METHOD_NNCF)
#: what ``python -m tode.deploy.quantize`` computes without ``--method``
DEFAULT_METHOD = METHOD_ONNXRUNTIME
#: the operators quantized (those of :func:`float_nodes` excepted)
QUANTIZED_OPS = ("Conv",)
#: node-name prefixes kept in float: the patch embedding, the last upsampling stage, the
#: final head and the transparency head (``mask_final``, a model with ``mask_head``)
FLOAT_PREFIXES = ("/encoder/patch_embed/", "/decoder/up4/", "/final", "/mask_final")
#: frames of the ``fit`` split used to calibrate by default
DEFAULT_CALIBRATION_FRAMES = 200
CALIBRATION_SPLIT = "fit"


def calibration_path(model_file: Path) -> Path:
    """Where the int8 calibration of a checkpoint (or ONNX file) is kept: beside it."""
    model_file = Path(model_file)
    return model_file.with_name(model_file.stem + CALIBRATION_SUFFIX)


def float_nodes(graph: Any) -> list[str]:
    """Names of the nodes of :data:`QUANTIZED_OPS` in the ONNX ``graph`` of a TODE export
    that stay in float: those under :data:`FLOAT_PREFIXES`, also where the export of a
    model with the transparency head wraps every name in
    :data:`tode.deploy.export.SPLIT_OUTPUTS_PREFIX`."""
    from tode.deploy.export import SPLIT_OUTPUTS_PREFIX

    wrapped = tuple(SPLIT_OUTPUTS_PREFIX + prefix for prefix in FLOAT_PREFIXES)
    return [node.name for node in graph.node if node.op_type in QUANTIZED_OPS
            and node.name.startswith(FLOAT_PREFIXES + wrapped)]


def _quantize(onnx_path: Path, out_path: Path, calibration: Path,
              reader: Any | None = None) -> None:
    """ORT's static quantization of ``onnx_path`` into ``out_path`` with the calibration
    cache ``calibration`` (computed from ``reader``'s frames and written there when
    ``reader`` is given), then marked int8 in its metadata."""
    import logging

    import onnx
    from onnxruntime.quantization import (
        CalibrationMethod,
        QuantFormat,
        QuantType,
        quantize_static,
    )

    proto = onnx.load(str(onnx_path))
    root = logging.getLogger()
    level = root.level
    root.setLevel(logging.ERROR)  # ORT logs advice (pre-processing) on the root logger
    try:
        quantize_static(str(onnx_path), str(out_path), reader, quant_format=QuantFormat.QDQ,
                        op_types_to_quantize=list(QUANTIZED_OPS),
                        nodes_to_exclude=float_nodes(proto.graph), per_channel=True,
                        activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8,
                        calibrate_method=CalibrationMethod.MinMax,
                        calibration_cache_path=str(calibration))
    finally:
        root.setLevel(level)
    quantized = onnx.load(str(out_path))
    if not any(node.op_type == "QuantizeLinear" for node in quantized.graph.node):
        raise InputError(f"{calibration}: the calibration does not match {onnx_path} "
                         "(nothing was quantized): calibrate again (python -m "
                         "tode.deploy.quantize)")
    metadata = {prop.key: prop.value for prop in proto.metadata_props}
    metadata[META_PRECISION] = "int8"
    onnx.helper.set_model_props(quantized, metadata)
    onnx.save(quantized, str(out_path))


def _read_calibration(calibration: Path) -> dict[str, Any]:
    try:
        record = json.loads(calibration.read_text(encoding="utf-8"))
        if not isinstance(record, dict):
            raise TypeError("not a JSON object")
        if record.get("CLS") != _qdq_record_cls():
            set(record["data"])
        return record
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise InputError(f"{calibration}: not an int8 calibration ({err})") from None


def _qdq_record_cls() -> str:
    from tode.deploy.qdq_record import RECORD_CLS

    return RECORD_CLS


def calibration_method(calibration: Path) -> str:
    """The method (:data:`METHODS`) of the int8 calibration file ``calibration``: ``nncf``
    for a QDQ record, ``onnxruntime`` for ONNX Runtime's ranges; InputError when it is
    not a calibration."""
    record = _read_calibration(calibration)
    return METHOD_NNCF if record.get("CLS") == _qdq_record_cls() else METHOD_ONNXRUNTIME


def _apply_record(onnx_path: Path, out_path: Path, record: dict[str, Any],
                  calibration: Path) -> None:
    """The QDQ record ``record`` (read from ``calibration``) applied to the float export
    ``onnx_path``, written to ``out_path`` and marked int8 in its metadata."""
    import onnx

    from tode.deploy.qdq_record import apply_record

    proto = onnx.load(str(onnx_path))
    dims = proto.graph.input[0].type.tensor_type.shape.dim
    size = [int(dims[3].dim_value), int(dims[2].dim_value)]
    if list(record.get("size", size)) != size:
        width, height = record["size"]
        raise InputError(f"{calibration}: its int8 record was made for the {width}x{height} "
                         f"export, this one is {size[0]}x{size[1]}: make one for this size "
                         "with python -m tode.deploy.quantize CHECKPOINT DATA --method nncf "
                         f"--size {size[0]}x{size[1]} (it replaces this file)")
    try:
        quantized = apply_record(proto, record)
    except InputError as err:
        raise InputError(f"{calibration}: {err}") from None
    metadata = {prop.key: prop.value for prop in proto.metadata_props}
    metadata[META_PRECISION] = "int8"
    onnx.helper.set_model_props(quantized, metadata)
    onnx.save(quantized, str(out_path))


def quantize_onnx(onnx_path: Path, out_path: Path, calibration: Path) -> None:
    """Quantize the float export ``onnx_path`` into ``out_path`` (atomically) with the
    calibration file ``calibration``: ONNX Runtime's ranges, or an NNCF QDQ record
    (:func:`calibration_method`); InputError when it is missing, not a calibration, or
    made for another export (an NNCF record: also another size)."""
    from tode.fileio import atomic_path

    if not calibration.is_file():
        raise InputError(f"{calibration}: no int8 calibration for this model (make one with "
                         "python -m tode.deploy.quantize CHECKPOINT DATA)")
    record = _read_calibration(calibration)
    with atomic_path(out_path) as tmp:
        if record.get("CLS") == _qdq_record_cls():
            _apply_record(onnx_path, tmp, record, calibration)
        else:
            _quantize(onnx_path, tmp, calibration)


def quantized_export(onnx_path: Path, model_file: Path, cache: bool,
                     scratch: Callable[[], Path]) -> Path:
    """The int8 version of the float export ``onnx_path`` of ``model_file`` (a checkpoint
    or ONNX file whose calibration lies beside it, :func:`calibration_path`): made once
    and kept in the cache folder beside the float export (the name holds both files'
    hashes), or in the folder ``scratch()`` gives when the cache is off or not writable.
    An ONNX file that is already quantized is returned as it is."""
    from tode.deploy.cache import cache_dir, file_digest

    calibration = next((c for c in (calibration_path(model_file), calibration_path(onnx_path))
                        if c.is_file()), None)
    name = (None if calibration is None
            else f"{file_digest(onnx_path)}-{file_digest(calibration)}-int8.onnx")
    if cache and name is not None and (cache_dir() / "onnx" / name).is_file():
        return cache_dir() / "onnx" / name
    import onnx

    header = onnx.load(str(onnx_path), load_external_data=False)
    if any(prop.key == META_PRECISION for prop in header.metadata_props):
        return onnx_path
    if calibration is None or name is None:
        raise InputError(f"{calibration_path(model_file)}: no int8 calibration for this model "
                         "(make one with python -m tode.deploy.quantize CHECKPOINT DATA)")
    path = cache_dir() / "onnx" / name
    if cache:
        with contextlib.suppress(OSError):
            quantize_onnx(onnx_path, path, calibration)
            return path
    path = scratch() / name
    quantize_onnx(onnx_path, path, calibration)
    return path


class _Frames:
    """ORT's calibration data reader over (rgb (1,3,h,w), depth (1,1,h,w)) float32 pairs."""

    def __init__(self, frames: Iterable[tuple[np.ndarray, np.ndarray]]) -> None:
        self._frames: Iterator[tuple[np.ndarray, np.ndarray]] = iter(frames)

    def get_next(self) -> dict[str, np.ndarray] | None:
        frame = next(self._frames, None)
        return None if frame is None else dict(zip(ONNX_INPUTS, frame, strict=True))


def compute_int8_calibration(onnx_path: Path,
                             frames: Iterable[tuple[np.ndarray, np.ndarray]],
                             calibration: Path) -> None:
    """Compute the int8 calibration of the float export ``onnx_path`` from ``frames``
    (network inputs: rgb (1,3,h,w) in [0, 1] and depth (1,1,h,w) metres, at the export's
    size and the checkpoint's preprocessing) and write it to ``calibration``."""
    from tode.fileio import atomic_path

    with tempfile.TemporaryDirectory(prefix="tode-calibrate-") as folder:
        cache = Path(folder) / "calibration.json"
        _quantize(onnx_path, Path(folder) / "int8.onnx", cache, _Frames(frames))
        with atomic_path(calibration) as tmp:
            tmp.write_bytes(cache.read_bytes())


def frame_indices(length: int, count: int, exclude: Iterable[int] = ()) -> np.ndarray:
    """Up to ``count`` indices of ``range(length)``, evenly spaced over those not in
    ``exclude`` (sorted, int64): the calibration frames, and the selection frames of
    accuracy control (excluding the calibration frames)."""
    candidates = np.setdiff1d(np.arange(length), np.fromiter(exclude, dtype=np.int64))
    if len(candidates) == 0 or count <= 0:
        return np.zeros(0, dtype=np.int64)
    picks = np.unique(np.linspace(0, len(candidates) - 1, min(count, len(candidates)))
                      .round().astype(int))
    return candidates[picks].astype(np.int64)


def _split_dataset(model: Any, data: Path, split: str, preprocessing: Any = None) -> Any:
    from tode.data import open_dataset

    return open_dataset("transcg", data, split,
                        preprocessing=preprocessing or model.preprocessing,
                        limit_gt=False, camera="d435")


def dataset_frames(model: Any, data: Path, split: str, count: int,
                   preprocessing: Any = None) -> list[tuple[np.ndarray, np.ndarray]]:
    """Up to ``count`` frames (evenly spaced, :func:`frame_indices`) of ``split`` of the
    ``tode synth`` set at ``data``, as the network inputs of ``model`` (its
    ``preprocessing``, or ``preprocessing``: size, colour resizing, raw depth outside its
    depth range missing): (rgb (1,3,h,w) in [0, 1], depth (1,1,h,w) metres) pairs."""
    dataset = _split_dataset(model, data, split, preprocessing)
    frames = []
    for i in frame_indices(len(dataset), count):
        item = dataset[int(i)]
        frames.append((item["rgb"][None].numpy(), item["depth"][None].numpy()))
    return frames


def selection_frames(model: Any, data: Path, split: str, count: int, calibration_count: int
                     ) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """Up to ``count`` frames of ``split`` other than the ``calibration_count`` frames
    :func:`dataset_frames` calibrates on, evenly spaced: (rgb (1,3,h,w), depth (1,1,h,w),
    GT depth (1,1,h,w) metres, transparent mask (1,1,h,w) bool), the frames accuracy
    control scores layers on."""
    dataset = _split_dataset(model, data, split)
    calibration = frame_indices(len(dataset), calibration_count)
    frames = []
    for i in frame_indices(len(dataset), count, calibration.tolist()):
        item = dataset[int(i)]
        frames.append((item["rgb"][None].numpy(), item["depth"][None].numpy(),
                       item["depth_gt"][None].numpy(), item["mask"][None].numpy()))
    return frames


if __name__ == "__main__":  # python -m tode.deploy.quantize: its command line
    from tode.deploy.cli_quantize import main

    sys.exit(main())
