"""The modes ``tode complete`` offers (an engine at a precision, from the engine registry
:data:`tode.deploy.runners.ENGINE_REGISTRY`), what each costs in accuracy and speed as
``benchmarks/speed.py`` measured it on each CPU family, and the default for this CPU.

``modes.json`` (package data, beside this module) is written by ``benchmarks/speed.py``: a
list of rows, one per mode and CPU family (:func:`tode.deploy.cpu.family_key`: the CPU
model with its relevant flags, both recorded in the row with OpenVINO's capability list),
each with the precision that really ran, latency at batch 1 (at 320x240 and at the bundled
model's size; None where not measured), the change of masked RMSE (% of float32's) and of
delta 1.05 (points) on the novel-shape synthetic set, and whether the mode is
*accuracy-preserving* (RMSE within 1%, delta 1.05 within 0.5 points).

The default (:func:`default_mode`) is the fastest accuracy-preserving mode that this CPU
really runs:

1. a mode counts only where the precision it asks for ran (a row whose ``precision_ran``
   differs, say bf16 compiled at f32, is no evidence) and where this CPU has units for it
   (:func:`tode.deploy.cpu.native_precisions`: bf16 only with BF16 units, int8 with INT8);
2. on a CPU family with measured latencies: the fastest such mode at the model's size;
3. on any other CPU (the fallback): the first mode of :func:`fallback_order` that is
   accuracy-preserving in every row that measured it and that this CPU runs natively;
4. nothing measured at all: OpenVINO f32 (the same arithmetic as the checkpoint).

:func:`choose_mode` applies the rule, with the flags or arguments that name a mode, for
``tode complete`` and ``DepthCompleter.from_checkpoint`` alike (one default for the
command and the API); :data:`EXACT_MODE` is the exact one, one argument away.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tode.deploy.cpu import CpuInfo, current_cpu, describe, family_key, native_precisions
from tode.deploy.runners import DEFAULT_PRECISION, ENGINE_REGISTRY, INT8, checkpoint_engines
from tode.errors import InputError

MODES_FILE = Path(__file__).with_name("modes.json")


@dataclass(frozen=True)
class Mode:
    """An engine (``tode.deploy.runners.ENGINES``) at one of its precisions."""

    engine: str
    precision: str

    @property
    def name(self) -> str:
        """``engine-precision``, e.g. ``openvino-bf16``."""
        return f"{self.engine}-{self.precision}"

    @classmethod
    def parse(cls, name: str) -> Mode:
        """The inverse of :attr:`name`."""
        engine, _, precision = name.rpartition("-")
        return cls(engine, precision)


#: a mode is accuracy-preserving when, on the accuracy set, its masked RMSE moves by at most
#: this percentage of float32's, and its delta 1.05 by at most these points
RMSE_CHANGE_PCT = 1.0
DELTA_105_CHANGE_PT = 0.5


def fallback_order() -> tuple[Mode, ...]:
    """The fallback's order for a CPU without measured latencies, from the engine
    registry: the engines by their ``fallback_rank`` (lowest first; those without one are
    never a fallback), each at its ``fallback_precisions``: the modes expected fastest
    first where the CPU has the units (int8 and bf16 kernels do several times the work per
    instruction of f32 ones), the exact ones last."""
    ranks = {e.name: e.fallback_rank for e in ENGINE_REGISTRY.values()
             if e.fallback_rank is not None}
    return tuple(Mode(name, p) for name in sorted(ranks, key=ranks.__getitem__)
                 for p in ENGINE_REGISTRY[name].fallback_precisions)


#: the fallback's order with the registry as it is at import (:func:`fallback_order`)
FALLBACK_ORDER = fallback_order()
#: when nothing is measured: the checkpoint's own arithmetic, compiled (the first-ranked
#: engine of the fallback at f32)
UNMEASURED_DEFAULT = Mode(FALLBACK_ORDER[0].engine, DEFAULT_PRECISION)
#: the exact mode: the checkpoint's own float32 arithmetic in the first engine that runs
#: checkpoints, PyTorch (``DepthCompleter.from_checkpoint(..., mode=EXACT_MODE.name)``,
#: ``tode complete --engine torch --precision f32``)
EXACT_MODE = Mode(checkpoint_engines()[0], DEFAULT_PRECISION)
#: what ``tode complete`` runs on a CUDA device (no CUDA mode measured yet: the exact one)
DEFAULT_CUDA_MODE = EXACT_MODE
#: why the CUDA default was chosen (the stderr line's phrase)
CUDA_REASON = "the exact mode on a CUDA device (no CUDA mode is measured yet)"
#: what an int8 mode computes in: only part of the network is quantized
#: (:mod:`tode.deploy.quantize`)
INT8_RAN = "int8 in the decoder's first three stages, f32 elsewhere"


@dataclass(frozen=True)
class Choice:
    """The default mode for one CPU and why (one phrase, for the stderr line)."""

    mode: Mode
    reason: str


def is_accuracy_preserving(rmse_change_pct: float, delta_105_change_pt: float) -> bool:
    """Whether a mode whose masked RMSE moved by ``rmse_change_pct`` (% of float32's) and
    whose delta 1.05 moved by ``delta_105_change_pt`` (points) preserves accuracy."""
    return (abs(rmse_change_pct) <= RMSE_CHANGE_PCT
            and abs(delta_105_change_pt) <= DELTA_105_CHANGE_PT)


def measured_rows(path: Path = MODES_FILE) -> list[dict[str, Any]]:
    """The rows of ``modes.json`` (empty when the file is missing)."""
    if not path.is_file():
        return []
    return list(json.loads(path.read_text(encoding="utf-8")).get("rows", []))


def measured_modes(cpu: CpuInfo | None = None, rows: list[dict[str, Any]] | None = None
                   ) -> dict[str, Any]:
    """One row per mode, as ``{"modes": {name: row}}`` (empty without rows): the row of
    ``cpu``'s family (default this CPU's) where it ran the precision asked for, else the
    first row of another CPU that did or did not record what ran (rows measured before
    ``precision_ran`` was recorded); a mode whose every row ran another precision is left
    out."""
    cpu = cpu or current_cpu()
    rows = measured_rows() if rows is None else rows
    own = {r["mode"]: r for r in family_rows(rows, cpu) if _ran_as_asked(r)}
    picked: dict[str, dict[str, Any]] = {}
    for row in rows:
        name = row["mode"]
        if name in own:
            picked[name] = own[name]
        elif name not in picked and (row.get("precision_ran") is None or _ran_as_asked(row)):
            picked[name] = row
    return {"modes": picked} if picked else {}


def row_cpu(row: dict[str, Any]) -> CpuInfo:
    """The CPU a row was measured on."""
    return CpuInfo.from_dict(row["cpu"])


def runs_natively(mode: Mode, cpu: CpuInfo) -> bool:
    """Whether ``cpu`` has units for ``mode``'s precision."""
    return mode.precision in native_precisions(cpu)


def _ran_as_asked(row: dict[str, Any]) -> bool:
    return row.get("precision_ran") == Mode.parse(row["mode"]).precision


def family_rows(rows: list[dict[str, Any]], cpu: CpuInfo) -> list[dict[str, Any]]:
    """The rows measured on ``cpu``'s family (same model name and relevant flags)."""
    key = family_key(cpu)
    return [r for r in rows if key is not None and family_key(row_cpu(r)) == key]


#: whether a mode can run the model at hand (int8 needs its calibration)
Available = Callable[[Mode], bool]


def fastest_preserving(rows: list[dict[str, Any]], cpu: CpuInfo,
                       available: Available | None = None) -> str | None:
    """The name of the fastest accuracy-preserving mode at the model's size among
    ``rows`` that ran at the precision asked for, that ``cpu`` runs natively and that is
    ``available``; None when none has a measured latency."""
    candidates = {r["mode"]: r["own_size_latency_ms"] for r in rows
                  if r["accuracy_preserving"] and _ran_as_asked(r)
                  and r.get("own_size_latency_ms") is not None
                  and runs_natively(Mode.parse(r["mode"]), cpu)
                  and (available is None or available(Mode.parse(r["mode"])))}
    return min(candidates, key=candidates.__getitem__) if candidates else None


def preserving_everywhere(rows: list[dict[str, Any]]) -> set[str]:
    """Modes accuracy-preserving in every row (on any CPU) that ran them as asked."""
    verdicts: dict[str, bool] = {}
    for row in rows:
        if _ran_as_asked(row):
            verdicts[row["mode"]] = verdicts.get(row["mode"], True) and row["accuracy_preserving"]
    return {name for name, ok in verdicts.items() if ok}


def default_mode(cpu: CpuInfo | None = None, rows: list[dict[str, Any]] | None = None,
                 available: Available | None = None) -> Choice:
    """``tode complete``'s mode on the CPU ``cpu`` (default this one) from the measured
    ``rows`` (default ``modes.json``) among the modes ``available`` for the model (default
    all): the rule of this module's docstring."""
    cpu = cpu or current_cpu()
    rows = measured_rows() if rows is None else rows
    fastest = fastest_preserving(family_rows(rows, cpu), cpu, available)
    if fastest is not None:
        return Choice(Mode.parse(fastest), "the fastest accuracy-preserving mode measured "
                      "on this CPU")
    preserving = preserving_everywhere(rows)
    for mode in fallback_order():
        if (mode.name in preserving and runs_natively(mode, cpu)
                and (available is None or available(mode))):
            return Choice(mode, "this CPU's speed is not measured: the first "
                          "accuracy-preserving mode it has units for")
    return Choice(UNMEASURED_DEFAULT, "no accuracy-preserving mode measured")


@dataclass(frozen=True)
class ModeChoice:
    """The mode a completer runs and how it came to be: ``reason`` is why it was chosen
    (None: the caller named the engine), ``precision_asked`` whether the caller gave the
    precision while the engine was chosen."""

    mode: Mode
    reason: str | None
    precision_asked: bool = False

    def describe(self, precision_ran: str) -> str:
        """One line naming the mode, why it runs and what the engine computes in
        (``precision_ran``, e.g. f32 where bf16 was asked on a CPU without bf16 units):
        what ``tode complete`` prints on stderr after its name."""
        precision = self.mode.precision
        if self.reason and self.precision_asked:
            why = f"engine of the default mode, {self.reason}; precision as asked"
        else:
            why = f"default: {self.reason}" if self.reason else "as asked"
        computes = INT8_RAN if precision_ran == INT8 else precision_ran
        ran = (f"computes in {computes}" if precision_ran == precision
               else f"asked for {precision}, computes in {computes} on this CPU")
        return f"mode {self.mode.name} ({why}; {ran})"


def default_choice(cpu: CpuInfo | None = None, checkpoint: Path | None = None) -> Choice:
    """This CPU's default :class:`Choice` for ``checkpoint`` (int8 only when its
    calibration lies beside it, :func:`tode.deploy.quantize.calibration_path`)."""
    from tode.deploy.quantize import calibration_path

    def available(mode: Mode) -> bool:
        return mode.precision != INT8 or (checkpoint is not None
                                          and calibration_path(checkpoint).is_file())

    return default_mode(cpu, available=available)


def mode_names() -> list[str]:
    """Every ``engine-precision`` of the engine registry, e.g. ``torch-f32``."""
    return [Mode(e.name, p).name for e in ENGINE_REGISTRY.values() for p in e.precisions]


def choose_mode(mode: str | None, engine: str | None, precision: str | None, device: str,
                cpu: CpuInfo | None = None, checkpoint: Path | None = None) -> ModeChoice:
    """The mode of ``DepthCompleter.from_checkpoint`` and ``tode complete`` alike: ``mode``
    (a name of :func:`mode_names`, e.g. ``torch-f32``, the exact one) when given;
    else an ``engine`` given at ``precision`` (default f32); else this CPU's
    :func:`default_choice` for ``checkpoint`` (``cpu``: a :class:`CpuInfo` instead of
    this machine's), at ``precision`` when given, or :data:`DEFAULT_CUDA_MODE` on a CUDA
    ``device``. InputError for an unknown mode name or a mode given with an engine or a
    precision (checking that the engine supports the precision is the registry's,
    :func:`tode.deploy.runners.check_engine`)."""
    if mode is not None:
        if engine is not None or precision is not None:
            raise InputError(f"mode={mode!r} names the engine and the precision: give "
                             "either mode or engine/precision")
        if mode not in mode_names():
            raise InputError(f"mode must be one of {', '.join(mode_names())}, got {mode!r}")
        return ModeChoice(Mode.parse(mode), None)
    if engine is not None:
        return ModeChoice(Mode(engine, precision or DEFAULT_PRECISION), None)
    if str(device).startswith("cuda"):
        chosen = Choice(DEFAULT_CUDA_MODE, CUDA_REASON)
    else:
        chosen = default_choice(cpu, checkpoint)
    return ModeChoice(Mode(chosen.mode.engine, precision or chosen.mode.precision),
                      chosen.reason, precision is not None)


def _latency(value: float | None) -> str:
    return "unmeasured" if value is None else f"{value:.0f} ms"


def modes_help(cpu: CpuInfo | None = None, rows: list[dict[str, Any]] | None = None) -> str:
    """The measured modes as lines for ``tode complete --help``: the rows of this CPU's
    family, else every row with the CPU it was measured on, and the default for this CPU."""
    cpu = cpu or current_cpu()
    rows = measured_rows() if rows is None else rows
    choice = default_mode(cpu, rows)
    if not rows:
        return (f"No measured modes (benchmarks/speed.py writes them); default here: "
                f"{choice.mode.name}.")
    own = family_rows(rows, cpu)
    shown = own or rows
    where = "this CPU" if own else "other CPUs (this one is not measured)"
    lines = [f"This CPU: {describe(cpu)}; default mode {choice.mode.name} ({choice.reason}).",
             f"Modes (--engine E --precision P) measured on {where} by benchmarks/speed.py: "
             "latency per frame at the model's size; masked RMSE / delta 1.05 change on the "
             "novel-shape synthetic set:"]
    for row in shown:
        verdict = "accuracy-preserving" if row["accuracy_preserving"] else "LOSES ACCURACY"
        ran = row.get("precision_ran")
        asked = Mode.parse(row["mode"]).precision
        note = "" if ran == asked else f" (ran as {ran or 'unrecorded'})"
        cpu_note = "" if own else f"  [{describe(row_cpu(row))}]"
        lines.append(f"  {row['mode']:<17} {_latency(row.get('own_size_latency_ms')):>10}, "
                     f"RMSE {row['rmse_change_pct']:+.2f}%, delta 1.05 "
                     f"{row['delta_105_change_pt']:+.2f} pt: {verdict}{note}{cpu_note}")
    return "\n".join(lines)
