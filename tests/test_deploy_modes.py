"""The modes of `tode complete`: the default is the fastest accuracy-preserving mode that
benchmarks/speed.py measured, --help shows every measured cost, unset flags resolve to
the default, and a checkpoint's export for the ONNX engines is made once and cached."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from tode.cli import main as tode_main
from tode.data.preprocess import Preprocessing
from tode.deploy import DepthCompleter
from tode.deploy import cache as cache_module
from tode.deploy.cpu import CpuInfo, current_cpu, family_key, native_precisions, read_cpuinfo
from tode.deploy.modes import (
    DEFAULT_CUDA_MODE,
    FALLBACK_ORDER,
    UNMEASURED_DEFAULT,
    Mode,
    ModeChoice,
    choose_mode,
    default_choice,
    default_mode,
    fastest_preserving,
    is_accuracy_preserving,
    measured_rows,
    modes_help,
)
from tode.deploy.runners import ENGINE_REGISTRY
from tode.deploy.validation import MASK_IOU_CHANGE
from tode.models import build_model, save_checkpoint

NET_SIZE = (64, 48)
#: what int8 may move a random network's output by, metres
INT8_TOLERANCE_M = 0.1
XEON = "Intel(R) Xeon(R) Processor @ 2.00GHz"
#: the CPUs of the issue: one with AMX bf16 units, one AVX-512F without bf16 (this
#: machine), an AVX2-only AMD EPYC; OpenVINO's capability lists as each reports them
AMX = CpuInfo(XEON, ("avx2", "avx512f", "avx512_vnni", "avx512_bf16", "amx_tile", "amx_bf16",
                     "amx_int8"), ("FP32", "BF16", "INT8", "BIN", "EXPORT_IMPORT"))
AVX512 = CpuInfo(XEON, ("avx2", "avx512f"), ("WINOGRAD", "FP32", "INT8", "BIN", "EXPORT_IMPORT"))
EPYC = CpuInfo("AMD EPYC 7B12", ("avx2",), ("FP32", "INT8", "BIN", "EXPORT_IMPORT"))


def _row(mode: str, cpu: CpuInfo, latency: float | None, preserving: bool = True,
         ran: str | None = None) -> dict:
    return {"mode": mode, "cpu": cpu.to_dict(), "precision_ran": ran or Mode.parse(mode).precision,
            "own_size_latency_ms": latency, "latency_ms": latency, "rmse_change_pct": 0.1,
            "delta_105_change_pt": 0.0, "accuracy_preserving": preserving}


#: what an AMX host measured: bf16 the fastest, f16 faster still but losing accuracy
AMX_ROWS = [_row("torch-f32", AMX, 116.0), _row("openvino-f32", AMX, 73.0),
            _row("openvino-bf16", AMX, 26.0), _row("openvino-f16", AMX, 20.0, preserving=False)]


def test_bf16_is_the_default_only_on_a_cpu_with_bf16_units() -> None:
    """The bug: the default was OpenVINO bf16 on every CPU, measured on one with AMX."""
    assert default_mode(AMX, AMX_ROWS).mode == Mode("openvino", "bf16")
    for cpu in (AVX512, EPYC):  # same model name as the AMX host, or another CPU
        assert "bf16" not in native_precisions(cpu)
        assert default_mode(cpu, AMX_ROWS).mode.precision != "bf16"
        assert default_mode(cpu, measured_rows()).mode.precision != "bf16"


def test_the_fallback_takes_the_first_preserving_mode_the_cpu_has_units_for() -> None:
    rows = [*AMX_ROWS, _row("openvino-int8", AVX512, None)]
    assert default_mode(EPYC, rows).mode == Mode("openvino", "int8")
    assert "not measured" in default_mode(EPYC, rows).reason
    assert default_mode(EPYC, AMX_ROWS).mode == Mode("openvino", "f32")
    int8_loses = [*AMX_ROWS, _row("openvino-int8", AVX512, None, preserving=False)]
    assert default_mode(EPYC, int8_loses).mode == Mode("openvino", "f32")
    assert default_mode(EPYC, []).mode == UNMEASURED_DEFAULT
    assert [m.name for m in FALLBACK_ORDER][-1] == "torch-f32"


def test_a_row_whose_precision_did_not_run_is_no_evidence() -> None:
    fake_f16 = [_row("openvino-f32", AVX512, 70.0),
                _row("openvino-f16", AVX512, 60.0, ran="f32")]
    faster_caps = CpuInfo(AVX512.model, AVX512.flags, (*AVX512.openvino_capabilities, "FP16"))
    assert fastest_preserving(fake_f16, faster_caps) == "openvino-f32"
    unmeasured = [_row("torch-f32", AVX512, None)]
    assert fastest_preserving(unmeasured, AVX512) is None


def test_a_cpu_family_is_its_model_name_with_its_flags() -> None:
    model, flags = read_cpuinfo("processor : 0\nmodel name : Some CPU\n"
                                "flags : fpu sse avx2 avx512f avx512_bf16 amx_bf16 ht\n")
    assert (model, flags) == ("Some CPU", ("avx2", "avx512f", "avx512_bf16", "amx_bf16"))
    assert family_key(AMX) != family_key(AVX512)
    assert family_key(CpuInfo(XEON, None, None)) is None
    assert native_precisions(AMX) == ("f32", "bf16", "int8")
    assert native_precisions(CpuInfo("x", ("avx2",), None)) == ("f32", "int8")


def test_every_row_of_modes_json_records_its_cpu_and_a_registered_mode() -> None:
    rows = measured_rows()
    assert rows, "src/tode/deploy/modes.json is missing: run benchmarks/speed.py"
    for row in rows:
        assert set(row["cpu"]) == {"model", "flags", "openvino_capabilities"}
        mode = Mode.parse(row["mode"])
        assert mode.precision in ENGINE_REGISTRY[mode.engine].precisions
        validation = row.get("validation")
        if validation is not None:  # the pooled validation set decided (docs/inference.md)
            judged = validation["verdict"]
            iou = judged["mask_iou_change"]
            assert row["accuracy_preserving"] == (
                is_accuracy_preserving(judged["rmse_change_pct"], judged["delta_105_change_pt"])
                and (iou is None or abs(iou) <= MASK_IOU_CHANGE))
            continue
        real = (row.get("real_d435_rmse_change_pct"), row.get("real_d435_delta_105_change_pt"))
        assert row["accuracy_preserving"] == (
            is_accuracy_preserving(row["rmse_change_pct"], row["delta_105_change_pt"])
            and (real[0] is None or is_accuracy_preserving(*real)))
    here = default_mode().mode
    assert here.precision in native_precisions(current_cpu())


def test_accuracy_preserving_means_rmse_within_1pct_and_delta_within_half_a_point() -> None:
    assert is_accuracy_preserving(1.0, -0.5) and is_accuracy_preserving(-0.2, 0.0)
    assert not is_accuracy_preserving(1.01, 0.0)
    assert not is_accuracy_preserving(0.0, -0.51)


def test_help_lists_the_measured_modes_with_their_cost(capsys: pytest.CaptureFixture[str]
                                                       ) -> None:
    assert tode_main(["complete", "--help"]) == 0
    shown = capsys.readouterr().out
    assert f"default mode {default_mode().mode.name}" in " ".join(shown.split())
    for engine in ENGINE_REGISTRY.values():
        assert f"{engine.name} {'|'.join(engine.precisions)}" in " ".join(shown.split())
    amx_help = modes_help(AMX, AMX_ROWS)
    assert "default mode openvino-bf16" in amx_help
    line = next(x for x in amx_help.splitlines() if x.strip().startswith("openvino-f16 "))
    assert "+0.10%" in line and "LOSES ACCURACY" in line and "20 ms" in line


def test_the_stderr_line_says_which_precision_ran() -> None:
    line = ModeChoice(Mode("openvino", "bf16"), None).describe("f32")
    assert line == "mode openvino-bf16 (as asked; asked for bf16, computes in f32 on this CPU)"
    int8 = ModeChoice(Mode("openvino", "int8"), "why").describe("int8")
    assert int8.endswith("computes in int8 in the decoder's first three stages, f32 "
                         "elsewhere)")
    # --precision without --engine: the engine is the default's, the precision the user's
    asked = ModeChoice(Mode("openvino", "f16"), "the fastest", precision_asked=True)
    assert asked.describe("f16") == ("mode openvino-f16 (engine of the default mode, the "
                                     "fastest; precision as asked; computes in f16)")


def resolve_mode(engine: str | None, precision: str | None, device: str,
                 cpu: CpuInfo | None = None) -> tuple[str, str]:
    """The (engine, precision) that :func:`choose_mode` picks from the flags alone."""
    mode = choose_mode(None, engine, precision, device, cpu).mode
    return mode.engine, mode.precision


def test_unset_flags_resolve_to_this_cpus_default_mode() -> None:
    amx = default_mode(AMX).mode
    assert resolve_mode(None, None, "cpu", AMX) == (amx.engine, amx.precision)
    default = default_mode(EPYC).mode
    assert resolve_mode(None, None, "cpu", EPYC) == (default.engine, default.precision)
    assert resolve_mode(None, None, "cuda:0") == (DEFAULT_CUDA_MODE.engine,
                                                  DEFAULT_CUDA_MODE.precision)
    assert resolve_mode("onnxruntime", None, "cpu") == ("onnxruntime", "f32")
    assert resolve_mode(None, "f32", "cpu", EPYC) == (default.engine, "f32")
    assert resolve_mode("torch", "bf16", "cpu") == ("torch", "bf16")


def test_an_export_is_made_once_and_reused(tmp_path: Path,
                                           monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("TODE_CACHE_DIR", str(tmp_path / "cache"))
    torch.manual_seed(0)
    checkpoint = tmp_path / "net.safetensors"
    save_checkpoint(build_model("tode"), checkpoint)
    first = DepthCompleter.from_checkpoint(checkpoint, engine="onnxruntime", size=NET_SIZE)
    exports = list((tmp_path / "cache" / "onnx").glob("*.onnx"))
    assert len(exports) == 1 and f"{NET_SIZE[0]}x{NET_SIZE[1]}" in exports[0].name

    import tode.deploy.export as export_module

    def no_export(*args: object, **kwargs: object) -> None:
        raise AssertionError("exported again")

    monkeypatch.setattr(export_module, "export_onnx", no_export)
    again = DepthCompleter.from_checkpoint(checkpoint, engine="onnxruntime", size=NET_SIZE)
    rgb = torch.rand(1, 3, NET_SIZE[1], NET_SIZE[0]).numpy()
    depth = (torch.rand(1, 1, NET_SIZE[1], NET_SIZE[0]) + 0.5).numpy()
    assert (first.runner(rgb, depth) == again.runner(rgb, depth)).all()


def test_an_unwritable_cache_exports_for_the_run_only(tmp_path: Path,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    monkeypatch.setattr(cache_module, "cache_dir", lambda: blocker)
    checkpoint = tmp_path / "net.safetensors"
    save_checkpoint(build_model("tode"), checkpoint)
    completer = DepthCompleter.from_checkpoint(checkpoint, engine="onnxruntime", size=NET_SIZE)
    out = completer.runner(torch.rand(1, 3, NET_SIZE[1], NET_SIZE[0]).numpy(),
                           (torch.rand(1, 1, NET_SIZE[1], NET_SIZE[0]) + 0.5).numpy())
    assert out.shape == (1, 1, NET_SIZE[1], NET_SIZE[0])
    assert blocker.read_text() == "not a folder"


def _tiny_checkpoint(folder: Path) -> Path:
    torch.manual_seed(0)
    checkpoint = folder / "net.safetensors"
    save_checkpoint(build_model("tode"), checkpoint,
                    Preprocessing(size=NET_SIZE, depth_range=(0.3, 1.5)))
    return checkpoint


def test_openvino_names_the_precision_it_compiled(tmp_path: Path,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("TODE_CACHE_DIR", str(tmp_path / "cache"))
    checkpoint = _tiny_checkpoint(tmp_path)
    f32 = DepthCompleter.from_checkpoint(checkpoint, engine="openvino", threads=1)
    assert f32.runner.precision_ran == "f32"
    native = native_precisions(current_cpu())
    if "f16" not in native:
        # f16 falls back to a precision the CPU has: f32, or bf16 where it has bf16 units
        # (seen on an AMD EPYC with AVX-512 bf16); never reported as f16
        f16 = DepthCompleter.from_checkpoint(checkpoint, engine="openvino", precision="f16",
                                             threads=1)
        assert f16.runner.precision_ran == ("bf16" if "bf16" in native else "f32")


def test_compiled_networks_are_cached_per_precision(tmp_path: Path,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    """An f32 and a bf16 compile of one export are kept apart, and an imported network
    computes exactly as the freshly compiled one (the mix-up of OpenVINO's own cache)."""
    import openvino

    monkeypatch.setenv("TODE_CACHE_DIR", str(tmp_path / "cache"))
    checkpoint = _tiny_checkpoint(tmp_path)
    rgb = torch.rand(1, 3, NET_SIZE[1], NET_SIZE[0]).numpy()
    depth = (torch.rand(1, 1, NET_SIZE[1], NET_SIZE[0]) + 0.5).numpy()
    fresh = {}
    for precision in ("bf16", "f32"):
        runner = DepthCompleter.from_checkpoint(checkpoint, engine="openvino", threads=1,
                                                precision=precision).runner
        fresh[precision] = (runner.precision_ran, runner(rgb, depth))
    blobs = sorted((tmp_path / "cache" / "openvino").glob("*.blob"))
    assert len(blobs) == 2 and {"-bf16-" in b.name for b in blobs} == {True, False}

    compiles = []
    original = openvino.Core.compile_model

    def counted(self, *args, **kwargs):
        compiles.append(args)
        return original(self, *args, **kwargs)

    monkeypatch.setattr(openvino.Core, "compile_model", counted)
    for precision in ("f32", "bf16"):  # the other order: a mix-up would swap them
        runner = DepthCompleter.from_checkpoint(checkpoint, engine="openvino", threads=1,
                                                precision=precision).runner
        assert runner.precision_ran == fresh[precision][0]
        assert (runner(rgb, depth) == fresh[precision][1]).all()
    assert compiles == []
    if fresh["bf16"][0] == "bf16":  # bf16 really ran: its output differs from f32's
        assert not (fresh["bf16"][1] == fresh["f32"][1]).all()


def test_int8_quantizes_the_export_and_keeps_the_listed_layers_in_float(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import onnx

    from tode.deploy.quantize import (
        QUANTIZED_OPS,
        calibration_path,
        compute_int8_calibration,
        float_nodes,
    )
    from tode.errors import InputError

    monkeypatch.setenv("TODE_CACHE_DIR", str(tmp_path / "cache"))
    checkpoint = _tiny_checkpoint(tmp_path)
    with pytest.raises(InputError, match="no int8 calibration"):
        DepthCompleter.from_checkpoint(checkpoint, engine="onnxruntime", precision="int8")
    export = next((tmp_path / "cache" / "onnx").glob("*.onnx"))
    generator = torch.Generator().manual_seed(3)
    frames = [(torch.rand(1, 3, NET_SIZE[1], NET_SIZE[0], generator=generator).numpy(),
               (0.5 + torch.rand(1, 1, NET_SIZE[1], NET_SIZE[0], generator=generator)).numpy())
              for _ in range(4)]
    compute_int8_calibration(export, frames, calibration_path(checkpoint))
    reference = DepthCompleter.from_checkpoint(checkpoint, engine="onnxruntime").runner
    for engine in ("onnxruntime", "openvino"):
        runner = DepthCompleter.from_checkpoint(checkpoint, engine=engine, precision="int8",
                                                threads=1).runner
        assert runner.precision_ran == "int8"
        rgb, depth = frames[0]
        out, expected = runner(rgb, depth), reference(rgb, depth)
        assert out.shape == expected.shape and 0 < np.abs(out - expected).max() < INT8_TOLERANCE_M
    quantized = onnx.load(str(next((tmp_path / "cache" / "onnx").glob("*-int8.onnx"))))
    dequantized = {o for n in quantized.graph.node if n.op_type == "DequantizeLinear"
                   for o in n.output}
    graph = onnx.load(str(export)).graph
    kept = set(float_nodes(graph))
    assert {k.split("/")[2] for k in kept if k.startswith("/decoder/")} == {"up4"}
    assert any(k.startswith("/final") for k in kept)
    constants = {i.name for i in graph.initializer} | {
        o for n in graph.node if n.op_type == "Constant" for o in n.output}
    weighted = {n.name: n.op_type for n in graph.node
                if n.op_type in ("Conv", "MatMul") and n.input[1] in constants}
    checked = 0
    for node in quantized.graph.node:
        if node.name in weighted:  # decoder convolutions int8 but up4's; the rest float
            quantized_here = node.op_type in QUANTIZED_OPS and node.name not in kept
            assert (node.input[1] in dequantized) == quantized_here, node.name
            checked += 1
    assert checked == len(weighted)


def test_int8_is_a_default_only_for_a_checkpoint_with_its_calibration(tmp_path: Path) -> None:
    from tode.deploy.quantize import calibration_path

    rows = [_row("openvino-f32", EPYC, 70.0), _row("openvino-int8", EPYC, 40.0)]
    assert default_mode(EPYC, rows).mode == Mode("openvino", "int8")
    checkpoint = tmp_path / "net.safetensors"
    assert default_mode(EPYC, rows, lambda m: m.precision != "int8").mode.precision == "f32"
    assert default_choice(EPYC, checkpoint).mode.precision != "int8"
    calibration_path(checkpoint).write_text("{}")
    here = default_mode(EPYC).mode
    assert default_choice(EPYC, checkpoint).mode == here


@pytest.mark.parametrize(("inputs", "head_convs"),
                         [("features", 2), ("pyramid", 7), ("pyramid+input", 11)])
def test_int8_of_a_model_with_the_head_keeps_the_same_nodes_in_float(
        tmp_path: Path, inputs: str, head_convs: int) -> None:
    """The export of a model with the transparency head names its nodes under a wrapper
    (``/net/...``): the encoder's patch embedding, ``up4`` and both heads (every conv of
    the pyramid head: four laterals, three more; and its input branch's four) stay in
    float there too, and the decoder's other convolutions are quantized."""
    import onnx

    from tode.deploy.export import export_onnx
    from tode.deploy.quantize import float_nodes

    torch.manual_seed(0)
    export_onnx(build_model("tode", mask_head=True, mask_head_inputs=inputs).eval(),
                tmp_path / "net.onnx", NET_SIZE)
    graph = onnx.load(str(tmp_path / "net.onnx")).graph
    convs = {n.name for n in graph.node if n.op_type == "Conv"}
    kept = set(float_nodes(graph))
    expected = {n for n in convs if n.startswith(("/net/encoder/patch_embed/",
                                                  "/net/decoder/up4/", "/net/final",
                                                  "/net/mask_final"))}
    assert len({n for n in expected if n.startswith("/net/mask_final")}) == head_convs
    assert kept == expected
    assert any(n.startswith("/net/decoder/up1/") for n in convs - kept)
