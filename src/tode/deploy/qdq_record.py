"""A quantized ONNX graph stored as its difference from the float export it was made from
(a *QDQ record*), so that the int8 model can be rebuilt from the float export at run time
with onnx and numpy alone: no calibration data and no quantizer (NNCF) installed.

:func:`make_record` compares a float export with the quantized graph a quantizer made from
it (NNCF's, :mod:`tode.deploy.nncf_int8`): nodes removed, nodes added (QuantizeLinear,
DequantizeLinear, SmoothQuant's Mul), nodes whose inputs were rewired, initializers
dropped, new or changed small tensors (scales, zero points, SmoothQuant factors, biases the
bias correction moved; stored exactly, base64) and the int8 weights. Those are not stored:
each is recomputed from its float weight (multiplied by the inverse of its SmoothQuant
activation factor, where one feeds the same product) with the stored per-channel scale and
zero point, rounded half to even and clipped to [-128, 127]; the few elements whose
recomputation differs from the quantizer's (a rounding tie, a last-bit difference of the
SmoothQuant factor) are stored as fixes, and a weight with many is stored whole.
:func:`make_record` rebuilds the graph from the record and checks it equals the
quantizer's, node for node and byte for byte, so :func:`apply_record` reproduces it exactly.

The record is tied to the export's node and tensor names, which the exporter numbers
through the whole graph: an export of the same checkpoint at another size numbers them
differently, so a record applies to the export at the size it was made for
(``record["size"]``) and :func:`apply_record` refuses a graph that lacks what it names.
"""

from __future__ import annotations

import base64
from collections.abc import Iterable
from typing import Any

import numpy as np

from tode.errors import InputError

#: ``record["CLS"]`` of a QDQ record (ONNX Runtime's calibration files say "TensorsData")
RECORD_CLS = "TodeQdqRecord"
RECORD_VERSION = 1
#: a recomputed int8 weight with more differing elements than this share is stored whole
MAX_FIX_SHARE = 0.01
#: SmoothQuant's Mul nodes end with this (NNCF's naming)
SMOOTH_QUANT_SUFFIX = "nncf_smooth_quant"
INT8_RANGE = (-128, 127)
#: NNCF names the int8 weight of float initializer ``W`` ``q_output_W_<n>``
WEIGHT_PREFIX = "q_output_"


def _encode(array: np.ndarray) -> dict[str, Any]:
    array = np.ascontiguousarray(array)
    return {"dtype": str(array.dtype), "dims": list(array.shape),
            "data": base64.b64encode(array.tobytes()).decode("ascii")}


def _decode(entry: dict[str, Any]) -> np.ndarray:
    return np.frombuffer(base64.b64decode(entry["data"]), dtype=np.dtype(entry["dtype"])
                         ).reshape(entry["dims"]).copy()


def _node_spec(node: Any) -> dict[str, Any]:
    import onnx

    return {"name": node.name, "op_type": node.op_type, "domain": node.domain,
            "inputs": list(node.input), "outputs": list(node.output),
            "attributes": {a.name: _attribute(onnx.helper.get_attribute_value(a))
                           for a in node.attribute}}


def _attribute(value: Any) -> Any:
    if isinstance(value, bytes):
        return value.decode("utf-8")
    if isinstance(value, (int, float, str)):
        return value
    if isinstance(value, (list, tuple)) and all(isinstance(v, (int, float)) for v in value):
        return list(value)
    raise InputError(f"QDQ record: attribute value {value!r} cannot be stored")


def _make_node(spec: dict[str, Any]) -> Any:
    import onnx

    return onnx.helper.make_node(spec["op_type"], spec["inputs"], spec["outputs"],
                                 name=spec["name"], domain=spec.get("domain") or None,
                                 **spec["attributes"])


def _smooth_factor(producers: dict[str, Any],
                   consumers: dict[str, list[Any]], weight_output: str,
                   arrays: dict[str, np.ndarray]) -> tuple[str, np.ndarray] | None:
    """The SmoothQuant activation factor (name, (C,) float32) of the product that reads the
    dequantized weight ``weight_output``, found by walking its other input back through
    QuantizeLinear / DequantizeLinear nodes to a SmoothQuant Mul; None without one."""
    for product in consumers.get(weight_output, []):
        if product.op_type not in ("MatMul", "Gemm"):
            continue
        tensor = next((i for i in product.input if i != weight_output), None)
        while tensor in producers:
            node = producers[tensor]
            if node.op_type == "Mul" and node.name.endswith(SMOOTH_QUANT_SUFFIX):
                name = next((i for i in node.input if i in arrays), None)
                return None if name is None else (name, arrays[name].reshape(-1))
            if node.op_type not in ("QuantizeLinear", "DequantizeLinear"):
                break
            tensor = node.input[0]
    return None


def _quantize_weight(weight: np.ndarray, scale: np.ndarray, zero_point: np.ndarray,
                     axis: int, smooth: np.ndarray | None) -> np.ndarray:
    """int8 of float ``weight`` (divided along axis 0 by the SmoothQuant activation factor
    ``smooth`` first) with per-channel ``scale`` / ``zero_point`` along ``axis``."""
    w = weight.astype(np.float32)
    if smooth is not None:
        shape = [1] * w.ndim
        shape[0] = smooth.size
        w = w * (np.float32(1.0) / smooth.astype(np.float32)).reshape(shape)
    shape = [1] * w.ndim
    shape[axis % w.ndim] = -1
    q = np.round(w / scale.astype(np.float32).reshape(shape)) + zero_point.astype(
        np.float32).reshape(shape)
    return np.clip(q, *INT8_RANGE).astype(np.int8)


def _arrays(model: Any) -> dict[str, np.ndarray]:
    from onnx import numpy_helper

    return {i.name: numpy_helper.to_array(i) for i in model.graph.initializer}


def make_record(float_model: Any, quantized: Any, **meta: Any) -> dict[str, Any]:
    """The record of ``quantized`` (an onnx ModelProto a quantizer made from the float
    ONNX ModelProto ``float_model``), with ``meta`` (method, size, frames, ...) merged in;
    checked by rebuilding ``quantized`` from it (InputError if that does not give the same
    graph)."""
    float_nodes = {n.name: n for n in float_model.graph.node}
    if len(float_nodes) != len(float_model.graph.node) or "" in float_nodes:
        raise InputError("QDQ record: the float export has unnamed or duplicate nodes")
    quant_nodes = {n.name: n for n in quantized.graph.node}
    float_arrays, quant_arrays = _arrays(float_model), _arrays(quantized)
    producers = {o: n for n in quantized.graph.node for o in n.output}
    consumers: dict[str, list[Any]] = {}
    for node in quantized.graph.node:
        for name in node.input:
            consumers.setdefault(name, []).append(node)
    tensors: dict[str, Any] = {}
    weights: dict[str, Any] = {}
    for name, array in quant_arrays.items():
        if name in float_arrays and np.array_equal(float_arrays[name], array) \
                and float_arrays[name].dtype == array.dtype:
            continue
        entry = (_weight_entry(name, array, quantized, float_arrays, quant_arrays, producers,
                               consumers)
                 if array.dtype == np.int8 and array.ndim >= 2 else None)
        if entry is None:
            tensors[name] = _encode(array)
        else:
            weights[name] = entry
    record = {"CLS": RECORD_CLS, "version": RECORD_VERSION, **meta,
              "removed": [n for n in float_nodes if n not in quant_nodes],
              "added": [_node_spec(n) for n in quantized.graph.node if n.name not in float_nodes],
              "rewired": {n.name: list(n.input) for n in quantized.graph.node
                          if n.name in float_nodes
                          and list(n.input) != list(float_nodes[n.name].input)},
              "dropped": [n for n in float_arrays if n not in quant_arrays],
              "tensors": tensors, "weights": weights}
    _check_same(apply_record(float_model, record), quantized)
    return record


def _weight_entry(name: str, array: np.ndarray, quantized: Any,
                  float_arrays: dict[str, np.ndarray], quant_arrays: dict[str, np.ndarray],
                  producers: dict[str, Any], consumers: dict[str, list[Any]]
                  ) -> dict[str, Any] | None:
    """How to recompute the int8 weight ``name`` from its float weight, or None (stored as
    it is) where its DequantizeLinear or float source is not found or too many elements
    differ."""
    dq = next((n for n in consumers.get(name, []) if n.op_type == "DequantizeLinear"), None)
    if dq is None or len(dq.input) < 3:
        return None
    scale, zero_point = quant_arrays.get(dq.input[1]), quant_arrays.get(dq.input[2])
    source = next((s for s in float_arrays if s not in quant_arrays
                   and name.startswith(f"{WEIGHT_PREFIX}{s}_")
                   and name[len(WEIGHT_PREFIX) + len(s) + 1:].isdigit()), None)
    if scale is None or zero_point is None or source is None \
            or float_arrays[source].shape != array.shape:
        return None
    axis = next((a.i for a in dq.attribute if a.name == "axis"), 1)
    smooth = _smooth_factor(producers, consumers, dq.output[0], quant_arrays)
    factor = None if smooth is None else smooth[1]
    if factor is not None and factor.size != array.shape[0]:
        return None
    rebuilt = _quantize_weight(float_arrays[source], scale, zero_point, axis, factor)
    wrong = np.flatnonzero(rebuilt.ravel() != array.ravel())
    if wrong.size > MAX_FIX_SHARE * array.size:
        return None
    return {"source": source, "scale": dq.input[1], "zero_point": dq.input[2], "axis": axis,
            "smooth": None if smooth is None else smooth[0], "dims": list(array.shape),
            "fixes": [wrong.tolist(), array.ravel()[wrong].tolist()]}


def _check_same(rebuilt: Any, quantized: Any) -> None:
    """InputError unless ``rebuilt`` has ``quantized``'s nodes and initializers."""
    def nodes(model: Any) -> dict[str, bytes]:
        return {n.name: n.SerializeToString() for n in model.graph.node}

    def inits(model: Any) -> dict[str, bytes]:
        from onnx import numpy_helper

        return {i.name: numpy_helper.to_array(i).tobytes() + str(i.data_type).encode()
                for i in model.graph.initializer}

    if nodes(rebuilt) != nodes(quantized) or inits(rebuilt) != inits(quantized):
        raise InputError("QDQ record: rebuilding the quantized graph from its record did not "
                         "give the same graph")


def _topological(nodes: Iterable[Any], available: set[str]) -> list[Any]:
    """``nodes`` in an order where each comes after the producers of its inputs (stable:
    the given order where it already is one); InputError where an input has no producer."""
    pending = list(nodes)
    produced = set(available) | {""}
    ordered: list[Any] = []
    while pending:
        rest = []
        for node in pending:
            if all(i in produced for i in node.input):
                ordered.append(node)
                produced.update(node.output)
            else:
                rest.append(node)
        if len(rest) == len(pending):
            missing = sorted({i for n in rest for i in n.input if i not in produced})[:3]
            raise InputError(f"the int8 record does not match this ONNX export (no tensor "
                             f"{', '.join(missing)}): it was made for another export; "
                             "calibrate again (python -m tode.deploy.quantize)")
        pending = rest
    return ordered


def apply_record(float_model: Any, record: dict[str, Any]) -> Any:
    """The quantized ModelProto rebuilt from the float export ``float_model`` (not
    modified) and a :func:`make_record` record; InputError when the export lacks a node or
    tensor the record names (a record made for another export, e.g. another size)."""
    import onnx
    from onnx import numpy_helper

    if record.get("CLS") != RECORD_CLS or record.get("version") != RECORD_VERSION:
        raise InputError(f"not a QDQ record of version {RECORD_VERSION}")
    model = onnx.ModelProto()
    model.CopyFrom(float_model)
    graph = model.graph
    names = {n.name for n in graph.node}
    missing = [n for n in (*record["removed"], *record["rewired"]) if n not in names]
    float_arrays = _arrays(float_model)
    missing += [w["source"] for w in record["weights"].values() if w["source"] not in float_arrays]
    if missing:
        raise InputError(f"the int8 record does not match this ONNX export (no node or tensor "
                         f"{', '.join(missing[:3])}): it was made for another export; "
                         "calibrate again (python -m tode.deploy.quantize)")
    removed = set(record["removed"])
    kept = [n for n in graph.node if n.name not in removed]
    for node in kept:
        if node.name in record["rewired"]:
            del node.input[:]
            node.input.extend(record["rewired"][node.name])
    dropped = set(record["dropped"]) | set(record["tensors"]) | set(record["weights"])
    arrays = {name: _decode(entry) for name, entry in record["tensors"].items()}
    for name, spec in record["weights"].items():
        smooth = None if spec["smooth"] is None else arrays[spec["smooth"]].reshape(-1)
        weight = _quantize_weight(float_arrays[spec["source"]], arrays[spec["scale"]],
                                  arrays[spec["zero_point"]], spec["axis"], smooth).ravel()
        index, values = spec["fixes"]
        weight[np.asarray(index, dtype=np.int64)] = np.asarray(values, dtype=np.int8)
        arrays[name] = weight.reshape(spec["dims"])
    initializers = [i for i in graph.initializer if i.name not in dropped]
    initializers += [numpy_helper.from_array(a, name) for name, a in arrays.items()]
    del graph.initializer[:]
    graph.initializer.extend(initializers)
    nodes = kept + [_make_node(spec) for spec in record["added"]]
    available = {i.name for i in graph.input} | {i.name for i in graph.initializer}
    ordered = _topological(nodes, available)
    del graph.node[:]
    graph.node.extend(ordered)
    return model
