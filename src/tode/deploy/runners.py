"""The engines that run a network, behind one small interface (:class:`Runner`), and
their registry (:data:`ENGINE_REGISTRY`): each entry builds its runner from a checkpoint
or an exported file (:meth:`Engine.open`), so adding an engine is a runner class and one
entry; ``tode complete``'s help, its modes (:mod:`tode.deploy.modes`) and
``benchmarks/speed.py`` read the registry.

A runner is called on a batch: ``rgb`` (N,3,h,w) float32 in [0, 1] and ``depth``
(N,1,h,w) float32 metres (0 = missing) -> (N,1,h,w) float32 metres, at the network size
h x w pixels, or, for a network with a mask head (``mask_head``), (N,2,h,w): channel 0
depth in metres, channel 1 the logit of the probability that the pixel belongs to a
transparent object (the network's own layout, :func:`tode.models.split_output`). It
carries the network's ``model_config``, its ``preprocessing`` (a
:class:`~tode.data.preprocess.Preprocessing`: size, depth range, colour resizing; the
network's own for torch, the ONNX file's record for the ONNX engines), ``mask_head``, and
``precision_ran``: the precision the engine really computes in, which can differ from the
one asked for (OpenVINO compiles f16 at f32 on a CPU without f16 units, and bf16 at f32 on
an AVX2-only CPU).

Engines and their precisions (:data:`ENGINE_REGISTRY`; ``Engine.summary`` says the same):

- ``torch``: the checkpoint in PyTorch; "f32", "bf16" (``torch.autocast`` bfloat16 on CPU
  or CUDA), "f16" (autocast float16, CUDA only); the output is cast to float32.
- ``onnxruntime``: an exported ONNX file in ONNX Runtime on the CPU; "f32", "int8" (the
  export quantized by :mod:`tode.deploy.quantize`).
- ``openvino``: an exported ONNX file in OpenVINO on the CPU; "f32", "bf16", "f16" (its
  ``INFERENCE_PRECISION_HINT``), "int8" (the quantized export). The compiled network is
  kept in the cache folder (:func:`tode.deploy.cache.compiled_name`: keyed by the file,
  input shapes, precision, threads, device, OpenVINO version and CPU), so a second run
  skips compiling. bf16 is several times faster on CPUs with AMX/AVX512-BF16 and moved
  the bundled network's output by up to 1.75 cm at single pixels while keeping its masked
  metrics (``modes.json``'s ``max_diff_m``).

The Python API and ``tode complete`` default alike to the fastest accuracy-preserving
mode this CPU runs (:func:`tode.deploy.modes.choose_mode`); torch f32 is exact.

Threads: every runner here may be called from several threads at once, and gives each
call the output a call alone would give, bit for bit (``tests/test_deploy_threads.py``).
The torch runner computes under ``torch.inference_mode()`` on a network in eval mode,
whose only per-call write is an idempotent memo (the Swin blocks' attention mask per
padded size, the same tensor whichever thread makes it); autocast and inference mode are
per-thread. ONNX Runtime's ``InferenceSession.run`` is thread-safe. An OpenVINO inference
request is not, so the OpenVINO runner keeps a :class:`RequestPool` per input shape: a
call borrows a free request (or makes one), runs it, copies the outputs out and gives it
back; a new shape is compiled once, under a lock. Each call keeps the calling thread's
own signal stack (:mod:`tode.deploy.signal_stack`), whichever thread it is.

This module imports neither torch nor the engines at import time: each runner imports its
engine when it is built.
"""

from __future__ import annotations

import contextlib
import json
import queue
import tempfile
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from tode.data.preprocess import Preprocessing, preprocessing_of
from tode.deploy.onnx_format import (
    META_PRECISION,
    ONNX_INPUTS,
    onnx_outputs,
    read_onnx_info,
)
from tode.deploy.signal_stack import keep_signal_stack
from tode.errors import InputError
from tode.fileio import read_safetensors_header
from tode.models.heads import has_mask_head

TORCH_PRECISIONS = ("f32", "bf16", "f16")
#: torch precisions that need a CUDA device
CUDA_ONLY_PRECISIONS = ("f16",)
ONNXRUNTIME_PRECISIONS = ("f32", "int8")
OPENVINO_PRECISIONS = ("f32", "bf16", "f16", "int8")
DEFAULT_PRECISION = "f32"
#: the precision whose runners need a quantized export
INT8 = "int8"
#: OpenVINO's name of each float precision (int8 files compile with f32 for what stays float)
OPENVINO_HINTS = {"f32": "f32", "bf16": "bf16", "f16": "f16", INT8: "f32"}
#: OpenVINO runtime-graph layers whose precision says what the network computes in
OPENVINO_COMPUTE_LAYERS = ("Convolution", "GroupConvolution", "Deconvolution", "MatMul",
                           "FullyConnected")
#: OpenVINO runtime precisions -> ours, strongest first
OPENVINO_RUNTIME_PRECISIONS = (("i8", INT8), ("u8", INT8), ("bf16", "bf16"), ("f16", "f16"))
#: file name of the ONNX export made for an ONNX engine when the cache is not writable
_EXPORT_NAME = "model.onnx"


#: output channels of a runner: depth, and the transparency logit of a mask head
DEPTH_CHANNELS = 1
MASK_HEAD_CHANNELS = 2


class Runner(Protocol):
    """The interface of every engine: ``runner(rgb (N,3,h,w), depth (N,1,h,w))`` float32
    (colour in [0, 1], depth in metres) -> (N,1,h,w) float32 metres, or (N,2,h,w) depth and
    transparency logit when ``mask_head`` (a runner without the attribute has no head);
    ``preprocessing``: what its inputs must go through (a runner without the attribute
    takes the package default, :func:`~tode.data.preprocess.preprocessing_of`);
    ``precision_ran``: the precision it really computes in."""

    model_config: dict[str, Any]
    preprocessing: Preprocessing
    mask_head: bool
    precision_ran: str

    def __call__(self, rgb: np.ndarray, depth: np.ndarray) -> np.ndarray: ...


def output_channels(mask_head: bool) -> int:
    """Channels of a runner's output: 2 with a mask head (depth, logit), else 1."""
    return MASK_HEAD_CHANNELS if mask_head else DEPTH_CHANNELS


class TorchRunner:
    """A network (an ``nn.Module``, in eval mode) in PyTorch on ``device`` at
    ``precision`` (see :data:`TORCH_PRECISIONS`). Safe to call from several threads: a
    call writes no state of the runner or the network but the Swin blocks' memo of their
    attention masks, which every thread fills with the same tensor."""

    def __init__(self, model: Any, device: str = "cpu", precision: str = DEFAULT_PRECISION
                 ) -> None:
        check_engine("torch", precision, device)
        self.model = model
        self.device = device
        self.precision = precision
        #: autocast computes in the precision asked for (emulated on a CPU without units)
        self.precision_ran = precision
        self.model_config: dict[str, Any] = dict(getattr(model, "model_config", {}) or {})
        self.preprocessing = preprocessing_of(model)
        self.mask_head = has_mask_head(model)

    def _autocast(self) -> contextlib.AbstractContextManager[Any]:
        import torch

        dtypes = {"bf16": torch.bfloat16, "f16": torch.float16}
        if self.precision not in dtypes:
            return contextlib.nullcontext()
        return torch.autocast(torch.device(self.device).type, dtype=dtypes[self.precision])

    def __call__(self, rgb: np.ndarray, depth: np.ndarray) -> np.ndarray:
        import torch

        with torch.inference_mode(), self._autocast():
            out = self.model(torch.from_numpy(rgb).to(self.device),
                             torch.from_numpy(depth).to(self.device))
        return out.float().cpu().numpy()


def _onnx_error(path: Path, err: Exception) -> InputError:
    return InputError(f"{path}: cannot load the ONNX model ({str(err).splitlines()[0]})")


def _file_precision(path: Path, metadata: dict[str, str], precision: str) -> str:
    """The precision of an ONNX file of ours (``int8`` for a quantized one, else ``f32``),
    checked against the ``precision`` asked for: an int8 run needs a quantized file."""
    stored = metadata.get(META_PRECISION, DEFAULT_PRECISION)
    if (precision == INT8) != (stored == INT8):
        raise InputError(f"{path}: a {stored} ONNX file cannot run at precision {precision} "
                         "(int8 runs the quantized export, tode.deploy.quantize)")
    return stored


class OnnxRuntimeRunner:
    """An exported ONNX file in ONNX Runtime on the CPU, inputs ``rgb`` and ``depth``;
    ``threads``: intra-op threads (None: its own choice); ``precision`` "int8" for a
    quantized file. Idle threads do not spin between calls, so that they leave the cores
    to the rest of the frame loop (and to other engines when a benchmark interleaves them).
    Safe to call from several threads (``InferenceSession.run`` is thread-safe)."""

    def __init__(self, path: Path, threads: int | None = None,
                 precision: str = DEFAULT_PRECISION) -> None:
        import onnxruntime as ort

        check_engine("onnxruntime", precision)
        options = ort.SessionOptions()
        options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        options.add_session_config_entry("session.intra_op.allow_spinning", "0")
        if threads:
            options.intra_op_num_threads = threads
            options.inter_op_num_threads = 1
        try:
            self.session = ort.InferenceSession(str(path), options,
                                                providers=["CPUExecutionProvider"])
        except Exception as err:  # ORT raises its own Fail/InvalidGraph types
            raise _onnx_error(path, err) from err
        metadata = self.session.get_modelmeta().custom_metadata_map
        info = read_onnx_info(path, [i.name for i in self.session.get_inputs()],
                              [o.name for o in self.session.get_outputs()], metadata)
        self.model_config, self.preprocessing = info.model_config, info.preprocessing
        self.mask_head = info.mask_head
        self.precision_ran = _file_precision(path, metadata, precision)

    def __call__(self, rgb: np.ndarray, depth: np.ndarray) -> np.ndarray:
        outputs = self.session.run(None, dict(zip(ONNX_INPUTS, (rgb, depth), strict=True)))
        return np.concatenate(outputs, axis=1) if len(outputs) > 1 else outputs[0]


def openvino_ran_precision(compiled: Any) -> str:
    """The precision a compiled OpenVINO network computes in, from its runtime graph: the
    strongest precision of its compute layers (:data:`OPENVINO_COMPUTE_LAYERS`), int8 if
    any runs quantized, else bf16 / f16 if any does, else f32."""
    found = set()
    for op in compiled.get_runtime_model().get_ordered_ops():
        info = op.get_rt_info()
        if str(info["layerType"].astype(str)) in OPENVINO_COMPUTE_LAYERS:
            found.add(str(info["runtimePrecision"].astype(str)))
    for runtime, ours in OPENVINO_RUNTIME_PRECISIONS:
        if runtime in found:
            return ours
    return DEFAULT_PRECISION


class RequestPool:
    """The inference requests of one compiled OpenVINO network, for callers on several
    threads (a request serves one inference at a time): :meth:`borrow` takes a free
    request or makes one, so the pool holds as many as calls ever ran at once, and starts
    with one."""

    def __init__(self, compiled: Any) -> None:
        self.compiled = compiled
        self._free: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self._free.put(compiled.create_infer_request())

    @contextlib.contextmanager
    def borrow(self) -> Iterator[Any]:
        """A request of this network, the caller's alone until the block ends; given back
        when the block ends normally (one whose block raised is dropped, not reused)."""
        try:
            request = self._free.get_nowait()
        except queue.Empty:
            request = self.compiled.create_infer_request()
        yield request
        self._free.put(request)


#: (rgb shape, depth shape) of an OpenVINO network's inputs, (N,3,h,w) and (N,1,h,w)
InputShapes = tuple[tuple[int, ...], tuple[int, ...]]


class OpenVinoRunner:
    """An exported ONNX file in OpenVINO on the CPU at ``precision`` (see
    :data:`OPENVINO_PRECISIONS`; "int8" for a quantized file), compiled once per input
    shape (static shapes let OpenVINO plan its kernels and memory for that shape), the
    batch-1 shape when built (so that :attr:`precision_ran` is known); ``threads``:
    inference threads (None: its own choice); ``compiled_cache``: a folder where compiled
    networks are kept between runs (None: compile every time).

    Safe to call from several threads: each shape's network has a :class:`RequestPool`,
    a new shape is compiled once under a lock, and each call keeps its thread's signal
    stack (:func:`~tode.deploy.signal_stack.keep_signal_stack`)."""

    @keep_signal_stack()
    def __init__(self, path: Path, threads: int | None = None,
                 precision: str = DEFAULT_PRECISION, compiled_cache: Path | None = None
                 ) -> None:
        import openvino

        check_engine("openvino", precision)
        self.path = Path(path)
        self.core = openvino.Core()
        self.compiled_cache = compiled_cache
        header = self._header()
        info = read_onnx_info(self.path, header["inputs"], header["outputs"],
                              header["metadata"])
        _file_precision(self.path, header["metadata"], precision)
        self.model_config, self.preprocessing = info.model_config, info.preprocessing
        self.mask_head = info.mask_head
        self.precision = precision
        self.threads = threads
        self.config: dict[str, Any] = {"INFERENCE_PRECISION_HINT": OPENVINO_HINTS[precision],
                                       "PERFORMANCE_HINT": "LATENCY"}
        if threads:
            self.config["INFERENCE_NUM_THREADS"] = int(threads)
        self._model: Any = None
        self._pools: dict[InputShapes, RequestPool] = {}
        #: held while a network is read or compiled (once per input shape)
        self._compile_lock = threading.Lock()
        height, width = header["height"], header["width"]
        first = self._pool((1, 3, height, width), (1, 1, height, width))
        self.precision_ran = openvino_ran_precision(first.compiled)

    def _header(self) -> dict[str, Any]:
        """The file's input and output names, metadata entries and static height and
        width. OpenVINO does not expose ONNX metadata, so they are read with onnx, and
        kept in :attr:`compiled_cache` beside the compiled networks (keyed by the file's
        hash), so that a cached run imports neither onnx nor the ONNX graph."""
        from tode.deploy.cache import file_digest

        record = (None if self.compiled_cache is None
                  else self.compiled_cache / f"{file_digest(self.path)}-header.json")
        if record is not None:
            with contextlib.suppress(OSError, ValueError):
                return dict(json.loads(record.read_text(encoding="utf-8")))
        import onnx

        try:  # external weights are not needed for the header
            proto = onnx.load(str(self.path), load_external_data=False)
        except Exception as err:  # onnx raises error types of its own
            raise _onnx_error(self.path, err) from err
        dims = proto.graph.input[0].type.tensor_type.shape.dim if proto.graph.input else []
        header = {"inputs": [i.name for i in proto.graph.input],
                  "outputs": [o.name for o in proto.graph.output],
                  "metadata": {prop.key: prop.value for prop in proto.metadata_props},
                  "height": int(dims[2].dim_value) if len(dims) == 4 else 0,
                  "width": int(dims[3].dim_value) if len(dims) == 4 else 0}
        if record is not None:
            from tode.fileio import write_text_atomic

            with contextlib.suppress(OSError):  # a read-only or full cache: not kept
                write_text_atomic(record, json.dumps(header) + "\n")
        return header

    def _read(self) -> Any:
        """The ONNX graph read by OpenVINO, once (called under :attr:`_compile_lock`)."""
        if self._model is None:
            try:
                self._model = self.core.read_model(str(self.path))
            except Exception as err:  # OpenVINO raises error types of its own
                raise _onnx_error(self.path, err) from err
        return self._model

    def _compile(self, shapes: InputShapes) -> Any:
        """The network compiled for ``shapes``, imported from :attr:`compiled_cache` when
        it holds this key and the import computes in the precision recorded at compile
        time, else compiled (and kept there when the folder is writable); called under
        :attr:`_compile_lock`."""
        from tode.deploy.cache import compiled_name

        def compile_now() -> Any:
            model = self._read().clone()
            model.reshape({name: list(s) for name, s in zip(ONNX_INPUTS, shapes, strict=True)})
            return self.core.compile_model(model, "CPU", self.config)

        if self.compiled_cache is None:
            return compile_now()
        blob = self.compiled_cache / compiled_name(self.path, shapes, self.precision,
                                                   self.threads)
        record = blob.with_suffix(".json")
        with contextlib.suppress(OSError, ValueError, RuntimeError):  # a stale or torn entry
            expected = json.loads(record.read_text(encoding="utf-8"))["precision_ran"]
            compiled = self.core.import_model(blob.read_bytes(), "CPU", self.config)
            if openvino_ran_precision(compiled) == expected:
                return compiled
        compiled = compile_now()
        from tode.fileio import write_bytes_atomic, write_text_atomic

        with contextlib.suppress(OSError):  # a read-only or full cache: not kept
            write_bytes_atomic(blob, compiled.export_model().getvalue())
            write_text_atomic(record, json.dumps(
                {"precision_ran": openvino_ran_precision(compiled)}) + "\n")
        return compiled

    def _pool(self, rgb_shape: tuple[int, ...], depth_shape: tuple[int, ...]) -> RequestPool:
        """The request pool of the network for inputs of ``rgb_shape`` (N,3,h,w) and
        ``depth_shape`` (N,1,h,w), compiled at the first call with them: once, however many
        threads ask for it at the same time."""
        key = (tuple(rgb_shape), tuple(depth_shape))
        pool = self._pools.get(key)
        if pool is None:
            with self._compile_lock:
                pool = self._pools.get(key)
                if pool is None:
                    pool = self._pools[key] = RequestPool(self._compile(key))
        return pool

    @keep_signal_stack()
    def __call__(self, rgb: np.ndarray, depth: np.ndarray) -> np.ndarray:
        with self._pool(rgb.shape, depth.shape).borrow() as request:
            request.infer(dict(zip(ONNX_INPUTS, (rgb, depth), strict=True)))
            # copied out before the request goes back to the pool for another call
            return np.concatenate([np.array(request.get_output_tensor(i).data,
                                            dtype=np.float32)
                                   for i in range(len(onnx_outputs(self.mask_head)))], axis=1)


@dataclass(frozen=True)
class RunOptions:
    """How a runner is built: ``precision`` (one its engine supports), torch ``device``,
    CPU ``threads`` of the ONNX engines (None: their own choice), the network ``size``
    (width, height) pixels of an export (None: the checkpoint's), ``onnx``: an export of
    the checkpoint to run instead of making one, and ``cache``: whether exports and
    compiled networks are kept in :func:`tode.deploy.cache.cache_dir`."""

    precision: str = DEFAULT_PRECISION
    device: str = "cpu"
    threads: int | None = None
    size: tuple[int, int] | None = None
    onnx: Path | None = None
    cache: bool = True


#: (checkpoint or ONNX file, options, the checkpoint already loaded or None) -> runner
Builder = Callable[[Path, RunOptions, Any], Runner]


@dataclass(frozen=True)
class Engine:
    """One registered engine.

    Attributes:
        name: what ``--engine`` takes.
        precisions: those it supports, the first its default.
        summary: one line for ``--help`` (what it runs, on what).
        build: its runner from a checkpoint or an ONNX file (see :meth:`open`).
        runs_onnx: its file kind: whether it runs an exported ONNX file (made from a
            checkpoint on demand) rather than the checkpoint itself.
        cuda_only: its precisions that need a CUDA device.
        set_threads: how its CPU threads are set for the whole process (torch's
            ``torch.set_num_threads``); None: its runner takes ``RunOptions.threads``.
        fallback_rank: its place in the default mode's fallback on a CPU without measured
            latencies (:func:`tode.deploy.modes.fallback_order`: lower first); None: never
            a fallback.
        fallback_precisions: the precisions that fallback tries, expected fastest first.
    """

    name: str
    precisions: tuple[str, ...]
    summary: str
    build: Builder
    runs_onnx: bool
    cuda_only: tuple[str, ...] = ()
    set_threads: Callable[[int], None] | None = None
    fallback_rank: int | None = None
    fallback_precisions: tuple[str, ...] = (DEFAULT_PRECISION,)

    def open(self, path: Path, options: RunOptions | None = None, model: Any = None
             ) -> Runner:
        """This engine's runner on ``path``, a checkpoint or an ``.onnx`` file, with
        ``options``; ``model``: the checkpoint already loaded (skips loading it again)."""
        options = options or RunOptions()
        check_engine(self.name, options.precision, options.device)
        return self.build(Path(path), options, model)

    def open_onnx(self, path: Path, threads: int | None = None,
                  precision: str = DEFAULT_PRECISION) -> Runner:
        """This engine's runner on the ONNX file ``path`` (:meth:`open` with those
        options)."""
        if not self.runs_onnx:
            raise InputError(f"{path}: the {self.name} engine runs checkpoints, not ONNX files")
        return self.open(path, RunOptions(precision=precision, threads=threads))


def is_onnx_file(path: Path) -> bool:
    """Whether ``path`` names an ONNX file (by its suffix)."""
    return Path(path).suffix.lower() == ".onnx"


def _load(path: Path, device: str, model: Any) -> Any:
    if model is not None:
        return model
    from tode.models import load_checkpoint

    return load_checkpoint(path, device)


def checkpoint_header(path: Path) -> tuple[dict[str, Any], Preprocessing] | None:
    """(model config, preprocessing) of a ``.safetensors`` checkpoint of ours, read from
    its header without torch or the weights (:func:`tode.fileio.read_safetensors_header`,
    as :func:`tode.models.load_checkpoint` reads it); None for other formats (their
    metadata is inside a torch pickle) or a file without our metadata."""
    if Path(path).suffix != ".safetensors":
        return None
    return read_safetensors_header(path)


def _build_torch(path: Path, options: RunOptions, model: Any) -> Runner:
    if is_onnx_file(path) or options.onnx is not None:
        raise InputError(f"{options.onnx or path}: the torch engine runs checkpoints, not ONNX "
                         f"files (engine {either(onnx_engines())} runs them)")
    return TorchRunner(_load(path, options.device, model), options.device, options.precision)


@contextlib.contextmanager
def _onnx_file(path: Path, options: RunOptions, model: Any) -> Iterator[Path]:
    """The ONNX file an ONNX engine runs for ``path``: the file itself, ``options.onnx``,
    or the checkpoint exported at ``options.size`` (default its recorded size) once and
    kept in :func:`~tode.deploy.cache.cache_dir` (written atomically; a temporary folder,
    gone after the block, when the cache is not writable or ``options.cache`` is off);
    for ``int8`` that file quantized (:func:`tode.deploy.quantize.quantized_export`)."""
    from tode.deploy.cache import cache_dir, export_name

    source = options.onnx if options.onnx is not None else path
    with contextlib.ExitStack() as stack:
        def scratch() -> Path:
            return Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="tode-export-")))

        if is_onnx_file(source) or options.onnx is not None:
            if not Path(source).is_file():
                raise InputError(f"{source}: ONNX file not found")
            onnx_path = Path(source)
        else:
            header = None if model is not None else checkpoint_header(path)
            if header is None:  # the checkpoint's preprocessing is inside its pickle
                model = _load(path, "cpu", model)
            recorded = header[1] if header is not None else preprocessing_of(model)
            size = tuple(options.size or recorded.size)
            onnx_path = cache_dir() / "onnx" / export_name(path, size)
            if not (options.cache and onnx_path.is_file()):
                from tode.deploy.export import export_onnx

                net = _load(path, "cpu", model)
                try:
                    if not options.cache:
                        raise OSError("cache off")
                    onnx_path.parent.mkdir(parents=True, exist_ok=True)
                    export_onnx(net, onnx_path, size)
                except OSError:  # a read-only or full cache: export for this run only
                    onnx_path = scratch() / _EXPORT_NAME
                    export_onnx(net, onnx_path, size)
        if options.precision == INT8:
            from tode.deploy.quantize import quantized_export

            onnx_path = quantized_export(onnx_path, path, options.cache, scratch)
        yield onnx_path


def _compiled_cache(options: RunOptions) -> Path | None:
    """Where compiled OpenVINO networks are kept (None with the cache off)."""
    from tode.deploy.cache import cache_dir

    return cache_dir() / "openvino" if options.cache else None


def _build_onnxruntime(path: Path, options: RunOptions, model: Any) -> Runner:
    with _onnx_file(path, options, model) as onnx_path:
        return OnnxRuntimeRunner(onnx_path, options.threads, options.precision)


def _build_openvino(path: Path, options: RunOptions, model: Any) -> Runner:
    with _onnx_file(path, options, model) as onnx_path:
        return OpenVinoRunner(onnx_path, options.threads, options.precision,
                              _compiled_cache(options))


def _set_torch_threads(threads: int) -> None:
    """The torch engine's CPU threads, for the whole process."""
    import torch

    torch.set_num_threads(threads)


#: engine name -> :class:`Engine`; the fallback ranks: OpenVINO first (its int8 and bf16
#: kernels where the CPU has the units), then ONNX Runtime, the exact torch f32 last
ENGINE_REGISTRY: dict[str, Engine] = {
    "torch": Engine("torch", TORCH_PRECISIONS, "the checkpoint in PyTorch (f16 on CUDA only)",
                    _build_torch, runs_onnx=False, cuda_only=CUDA_ONLY_PRECISIONS,
                    set_threads=_set_torch_threads, fallback_rank=2),
    "onnxruntime": Engine("onnxruntime", ONNXRUNTIME_PRECISIONS,
                          "an ONNX export in ONNX Runtime on the CPU", _build_onnxruntime,
                          runs_onnx=True, fallback_rank=1),
    "openvino": Engine("openvino", OPENVINO_PRECISIONS,
                       "an ONNX export in OpenVINO on the CPU (compiled once, cached)",
                       _build_openvino, runs_onnx=True, fallback_rank=0,
                       fallback_precisions=(INT8, "bf16", DEFAULT_PRECISION)),
}


def engine_names() -> tuple[str, ...]:
    """The registered engines, in registry order (what ``--engine`` takes)."""
    return tuple(ENGINE_REGISTRY)


def precision_names() -> tuple[str, ...]:
    """Every precision some registered engine supports, in order (``--precision``)."""
    return tuple(dict.fromkeys(p for e in ENGINE_REGISTRY.values() for p in e.precisions))


def onnx_engines() -> tuple[str, ...]:
    """The registered engines that run ONNX files, in registry order."""
    return tuple(e.name for e in ENGINE_REGISTRY.values() if e.runs_onnx)


def checkpoint_engines() -> tuple[str, ...]:
    """The registered engines that run the checkpoint itself, in registry order."""
    return tuple(e.name for e in ENGINE_REGISTRY.values() if not e.runs_onnx)


def either(names: tuple[str, ...]) -> str:
    """``'a'``, ``'a' or 'b'``, ``'a', 'b' or 'c'``: names for a message."""
    quoted = [f"'{name}'" for name in names]
    return " or ".join([", ".join(quoted[:-1]), quoted[-1]] if len(quoted) > 1 else quoted)


def engine_for_file(engine: str, path: Path) -> str:
    """The engine that runs ``path`` when ``engine`` was chosen: ``engine`` itself, but for
    an ONNX file given to an engine that runs checkpoints, the first registered engine
    that runs ONNX files."""
    spec = ENGINE_REGISTRY.get(engine)
    if is_onnx_file(path) and spec is not None and not spec.runs_onnx:
        return onnx_engines()[0]
    return engine


#: the engines and precisions of the registry as it is at import
#: (:func:`engine_names`, :func:`precision_names` read it as it is now)
ENGINES = engine_names()
#: every precision some engine supports, in order
PRECISIONS = precision_names()


def engines_help() -> str:
    """Each engine with its precisions, for ``--help`` (read from the registry)."""
    return "; ".join(f"{e.name} {'|'.join(e.precisions)}: {e.summary}"
                     for e in ENGINE_REGISTRY.values())


def check_engine(engine: str, precision: str = DEFAULT_PRECISION, device: str | None = None
                 ) -> Engine:
    """The registered ``engine`` if it supports ``precision`` (on ``device``, for the
    CUDA-only torch precisions); InputError naming the choices otherwise."""
    if engine not in ENGINE_REGISTRY:
        raise InputError(f"engine must be one of {', '.join(engine_names())}, got {engine!r}")
    spec = ENGINE_REGISTRY[engine]
    if precision not in spec.precisions:
        raise InputError(f"precision {precision!r} is not supported by the {engine} engine "
                         f"(choose from {', '.join(spec.precisions)})")
    if (precision in spec.cuda_only and device is not None
            and not str(device).startswith("cuda")):
        raise InputError(f"precision {precision!r} of the {engine} engine needs a CUDA device, "
                         f"got device {device!r}")
    return spec
