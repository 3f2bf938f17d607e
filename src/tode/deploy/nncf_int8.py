"""INT8 of the whole network with NNCF (``nncf``, the ``int8`` extra; imported only here,
only to calibrate): post-training quantization of the float ONNX export with NNCF's
transformer model type (``nncf.ModelType.TRANSFORMER``: SmoothQuant before the encoder's
linear layers, LayerNorm, Softmax and the other non-linear operations kept in float,
weights per output channel, activations per tensor) on calibration frames of a ``tode
synth`` set's ``fit`` split, and optionally NNCF's accuracy-controlled quantization
(``nncf.quantize_with_accuracy_control``), which puts back in float the quantized layers
that cost the most on other frames of the same split (the selection frames), never a
validation or test split.

The result is kept as a QDQ record (:mod:`tode.deploy.qdq_record`) in the checkpoint's
``<stem>.int8-calibration.json`` (:func:`tode.deploy.quantize.calibration_path`), so that
a run quantizes the export from the record with onnx and numpy alone (no NNCF, no data)
and caches the result like ONNX Runtime's path (:func:`tode.deploy.quantize.quantized_export`).

What stays in float besides what NNCF's transformer type keeps there: the nodes under
:data:`NNCF_FLOAT_PREFIXES` (see its comment for the measurement that chose them).
"""

from __future__ import annotations

import contextlib
import json
import logging
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from tode.deploy.onnx_format import ONNX_INPUTS
from tode.errors import InputError

#: the NNCF version the records were made and tested with (pyproject's ``int8`` extra)
NNCF_VERSION = "3.4.0"
#: node-name prefixes kept in float in the NNCF int8 model (also under the mask-head
#: export's ``/net`` prefix): the patch embedding that reads the raw colour and depth (an
#: 8-bit input would step the depth by about 6 mm over 0-1.5 m), the last upsampling stage,
#: the final depth head and the transparency head, as in ONNX Runtime's int8 mode
#: (:data:`tode.deploy.quantize.FLOAT_PREFIXES`); the encoder's linear layers and the
#: decoder's first three stages are quantized. Chosen on frames of the ``fit`` split
#: (docs/inference.md, INT8).
NNCF_FLOAT_PREFIXES = ("/encoder/patch_embed/", "/decoder/up4/", "/final", "/mask_final")
#: the operators NNCF quantizes that :data:`NNCF_FLOAT_PREFIXES` can exclude
WEIGHTED_OPS = ("Conv", "ConvTranspose", "MatMul", "Gemm")
#: the record's ``method``
METHOD = "nncf"
#: accuracy control: the score a quantized model may lose on the selection frames, in
#: units where 1% more masked RMSE and 0.01 less mask IoU each cost 1 (:func:`selection_score`)
DEFAULT_MAX_DROP = 1.0
#: accuracy control: layers ranked on this many selection frames, and at most this many
#: groups of quantizers put back in float
RANKING_FRAMES = 4
MAX_ITERATIONS = 6


def import_nncf() -> Any:
    """The ``nncf`` module; InputError in one line when it is not installed."""
    try:
        import nncf
    except ImportError:
        raise InputError(f"NNCF is not installed: pip install 'tode[int8]' (nncf=={NNCF_VERSION}) "
                         "to calibrate int8 with --method nncf") from None
    return nncf


def float_node_names(graph: Any, prefixes: Sequence[str] = NNCF_FLOAT_PREFIXES) -> list[str]:
    """Names of the :data:`WEIGHTED_OPS` nodes of the ONNX ``graph`` of a TODE export under
    ``prefixes``, also where the export of a model with the transparency head wraps every
    name in :data:`tode.deploy.export.SPLIT_OUTPUTS_PREFIX`."""
    from tode.deploy.export import SPLIT_OUTPUTS_PREFIX

    wanted = tuple(prefixes) + tuple(SPLIT_OUTPUTS_PREFIX + p for p in prefixes)
    return [n.name for n in graph.node if n.op_type in WEIGHTED_OPS and n.name.startswith(wanted)]


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    """NNCF's info lines off (its logger to warnings), and its ONNX graph builder made
    linear in the graph's size (:func:`_memoized_parents`)."""
    logger = logging.getLogger("nncf")
    level = logger.level
    logger.setLevel(logging.WARNING)
    try:
        with _memoized_parents():
            yield
    finally:
        logger.setLevel(level)


@contextlib.contextmanager
def _memoized_parents() -> Iterator[None]:
    """NNCF 3.4's ONNX graph builder asks, for every node it classifies, for the map of
    each tensor to the node that outputs it, rebuilt from the whole graph each time: on our
    10,000-node export that took 390 of the 560 seconds of one quantization on 2 cores.
    Within one graph build the model does not change, so the map is kept for the model
    being built (by identity) and dropped when the build ends. Nothing is patched where
    NNCF's modules are not laid out as in 3.4."""
    try:
        from nncf.onnx.graph import nncf_graph_builder
        from nncf.onnx.graph.metatypes import onnx_metatypes
    except ImportError:
        yield
        return
    original = getattr(onnx_metatypes, "get_parents_node_mapping", None)
    converter = getattr(nncf_graph_builder, "GraphConverter", None)
    build = getattr(converter, "create_nncf_graph", None)
    if original is None or build is None:
        yield
        return
    memo: dict[str, Any] = {}

    def parents(model: Any) -> Any:
        if not memo.get("building"):
            return original(model)
        if memo.get("model") is not model:
            memo["model"], memo["map"] = model, original(model)
        return memo["map"]

    def create(onnx_model: Any) -> Any:
        memo["building"] = True
        try:
            return build(onnx_model)
        finally:
            memo.clear()

    onnx_metatypes.get_parents_node_mapping = parents
    converter.create_nncf_graph = staticmethod(create)
    try:
        yield
    finally:
        onnx_metatypes.get_parents_node_mapping = original
        converter.create_nncf_graph = staticmethod(build)


def _items(frames: Sequence[tuple[np.ndarray, np.ndarray]]) -> list[dict[str, np.ndarray]]:
    return [dict(zip(ONNX_INPUTS, frame, strict=True)) for frame in frames]


def quantize_model(model: Any, frames: Sequence[tuple[np.ndarray, np.ndarray]],
                   float_nodes: Sequence[str]) -> Any:
    """NNCF's int8 of the float ONNX ModelProto ``model`` (transformer model type),
    calibrated on ``frames`` (rgb (1,3,h,w) in [0, 1], depth (1,1,h,w) metres), the nodes
    ``float_nodes`` kept in float."""
    nncf = import_nncf()
    with _quiet():
        return nncf.quantize(model, nncf.Dataset(_items(frames)),
                             model_type=nncf.ModelType.TRANSFORMER, subset_size=len(frames),
                             ignored_scope=nncf.IgnoredScope(names=list(float_nodes),
                                                             validate=False))


#: a selection frame: network inputs rgb (1,3,h,w) and depth (1,1,h,w), GT depth (1,1,h,w)
#: metres and transparent mask (1,1,h,w) bool
SelectionFrame = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def _session(model: Any) -> Any:
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.add_session_config_entry("session.intra_op.allow_spinning", "0")
    return ort.InferenceSession(model.SerializeToString(), options,
                                providers=["CPUExecutionProvider"])


def frame_scores(model: Any, frames: Sequence[SelectionFrame]) -> tuple[np.ndarray, np.ndarray]:
    """Per frame of ``frames``: masked RMSE (metres, ``transcg`` protocol; NaN for a frame
    without scored pixels) and mask confusion counts (N,3) of the ONNX ``model`` in ONNX
    Runtime."""
    import torch

    from tode.metrics import frame_metrics, mask_counts

    session = _session(model)
    rmse, counts = [], []
    for rgb, depth, gt, mask in frames:
        outputs = session.run(None, dict(zip(ONNX_INPUTS, (rgb, depth), strict=True)))
        values, _ = frame_metrics(torch.from_numpy(outputs[0]), torch.from_numpy(gt),
                                  torch.from_numpy(mask))
        rmse.append(float(values[0, 0]))
        counts.append(mask_counts(torch.from_numpy(outputs[1]), torch.from_numpy(mask),
                                  torch.from_numpy(gt))[0].numpy() if len(outputs) > 1
                      else np.zeros(3, np.int64))
    return np.asarray(rmse), np.asarray(counts)


def selection_score(rmse: np.ndarray, counts: np.ndarray, reference_rmse: float) -> float:
    """The accuracy-control score of frames' masked RMSE ``rmse`` (N,) metres and mask
    counts ``counts`` (N,3) (true positives, false positives, false negatives): ``-100 *
    mean RMSE / reference_rmse + 100 * pooled IoU``, so that 1% more RMSE or 0.01 less IoU
    each lower it by 1 (higher is better, as NNCF wants)."""
    tp, fp, fn = counts.sum(axis=0).astype(np.float64)
    iou = tp / (tp + fp + fn) if tp + fp + fn > 0 else 0.0
    return float(-100.0 * np.nanmean(rmse) / reference_rmse + 100.0 * iou)


def accuracy_controlled(model: Any, frames: Sequence[tuple[np.ndarray, np.ndarray]],
                        selection: Sequence[SelectionFrame], float_nodes: Sequence[str],
                        max_drop: float = DEFAULT_MAX_DROP,
                        max_iterations: int = MAX_ITERATIONS,
                        log: Callable[[str], None] | None = None) -> Any:
    """NNCF's accuracy-controlled int8 of the float ONNX ``model``: :func:`quantize_model`
    on ``frames``, then the quantizers that lower :func:`selection_score` on the
    ``selection`` frames the most are put back in float (ranked on
    :data:`RANKING_FRAMES` of them), one group at a time, until the score is within
    ``max_drop`` of the float model's or ``max_iterations`` groups are back."""
    nncf = import_nncf()
    from nncf.quantization.advanced_parameters import AdvancedAccuracyRestorerParameters

    reference_rmse = float(np.nanmean(frame_scores(model, selection)[0]))

    def validate(candidate: Any, items: Any) -> tuple[float, list[float]]:
        chosen = list(items)
        rmse, counts = frame_scores(candidate, chosen)
        per_frame = [selection_score(rmse[i:i + 1], counts[i:i + 1], reference_rmse)
                     for i in range(len(chosen))]
        score = selection_score(rmse, counts, reference_rmse)
        if log is not None and len(chosen) > 1:
            log(f"accuracy control: score {score:.3f} on {len(chosen)} frames")
        return score, per_frame

    parameters = AdvancedAccuracyRestorerParameters(
        max_num_iterations=max_iterations, ranking_subset_size=min(RANKING_FRAMES,
                                                                   len(selection)),
        num_ranking_workers=1)
    with _quiet():
        return nncf.quantize_with_accuracy_control(
            model, nncf.Dataset(_items(frames)), nncf.Dataset(list(selection)), validate,
            max_drop=max_drop, drop_type=nncf.DropType.ABSOLUTE,
            model_type=nncf.ModelType.TRANSFORMER, subset_size=len(frames),
            ignored_scope=nncf.IgnoredScope(names=list(float_nodes), validate=False),
            advanced_accuracy_restorer_parameters=parameters)


def compute_nncf_calibration(onnx_path: Path, frames: Sequence[tuple[np.ndarray, np.ndarray]],
                             calibration: Path, *,
                             selection: Sequence[SelectionFrame] | None = None,
                             max_drop: float = DEFAULT_MAX_DROP,
                             prefixes: Sequence[str] = NNCF_FLOAT_PREFIXES,
                             source: str = "", log: Callable[[str], None] | None = None
                             ) -> dict[str, Any]:
    """NNCF's int8 of the float export ``onnx_path`` calibrated on ``frames`` (with
    accuracy control on ``selection`` when given), written to ``calibration`` as a QDQ
    record (:func:`tode.deploy.qdq_record.make_record`); returns the record. ``source``
    says where the frames came from (kept in the record)."""
    import onnx

    from tode.deploy.qdq_record import make_record
    from tode.fileio import write_text_atomic

    model = onnx.load(str(onnx_path))
    dims = model.graph.input[0].type.tensor_type.shape.dim
    size = [int(dims[3].dim_value), int(dims[2].dim_value)]
    float_nodes = float_node_names(model.graph, prefixes)
    if selection:
        quantized = accuracy_controlled(model, frames, selection, float_nodes, max_drop,
                                        log=log)
    else:
        quantized = quantize_model(model, frames, float_nodes)
    nncf = import_nncf()
    record = make_record(model, quantized, method=METHOD, nncf_version=nncf.__version__,
                         model_type="transformer", size=size, frames=len(frames),
                         selection_frames=len(selection or ()), max_drop=max_drop,
                         float_prefixes=list(prefixes), source=source)
    write_text_atomic(calibration, json.dumps(record) + "\n")
    return record
