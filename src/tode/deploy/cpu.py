"""What this CPU can run: its model name, the instruction-set flags that decide which
precisions have hardware units, and OpenVINO's own capability list.

A precision "runs natively" when the CPU has units for it: bf16 needs AVX512-BF16 or AMX
(OpenVINO lists ``BF16`` in ``OPTIMIZATION_CAPABILITIES``), f16 needs ``FP16`` there, int8
needs ``INT8`` (AVX2 and later; VNNI/AMX make it faster). Without the units OpenVINO either
compiles the network at f32 instead (an AVX2-only CPU asked for bf16) or emulates the
precision (an AVX-512F CPU without BF16 compiles bf16 and reports it), neither of which is
the fast mode that was measured; :mod:`tode.deploy.modes` uses :func:`native_precisions`
to choose ``tode complete``'s default.

The CPU *family* of a measurement (:func:`family_key`) is the model name with the relevant
flags: cloud machines share one model name ("Intel(R) Xeon(R) Processor") across hosts with
and without AMX, so the name alone does not identify what ran.
"""

from __future__ import annotations

import functools
import platform
from dataclasses import dataclass
from pathlib import Path
from typing import Any

#: /proc/cpuinfo flags that decide which precisions have units, in order of appearance
RELEVANT_FLAGS = ("avx2", "avx512f", "avx512_vnni", "avx_vnni", "avx512_bf16", "avx512_fp16",
                  "amx_tile", "amx_bf16", "amx_int8", "amx_fp16")
#: OpenVINO capability -> our precision name (:data:`tode.deploy.runners.PRECISIONS`)
CAPABILITY_PRECISIONS = {"FP32": "f32", "BF16": "bf16", "FP16": "f16", "INT8": "int8"}
CPUINFO = Path("/proc/cpuinfo")


@dataclass(frozen=True)
class CpuInfo:
    """One CPU as far as precisions go.

    Attributes:
        model: the model name (/proc/cpuinfo ``model name``, else the platform's).
        flags: the :data:`RELEVANT_FLAGS` it has, in that order; None when unknown (not
            Linux, or a measurement recorded before flags were).
        openvino_capabilities: OpenVINO's ``OPTIMIZATION_CAPABILITIES`` of its CPU device
            (e.g. ``("FP32", "INT8", ...)``); None when unknown.
    """

    model: str
    flags: tuple[str, ...] | None
    openvino_capabilities: tuple[str, ...] | None

    def to_dict(self) -> dict[str, Any]:
        """The JSON form recorded with each row of ``modes.json``."""
        return {"model": self.model,
                "flags": None if self.flags is None else list(self.flags),
                "openvino_capabilities": None if self.openvino_capabilities is None
                else list(self.openvino_capabilities)}

    @classmethod
    def from_dict(cls, record: dict[str, Any]) -> CpuInfo:
        """The inverse of :meth:`to_dict`."""
        flags, caps = record.get("flags"), record.get("openvino_capabilities")
        return cls(str(record["model"]), None if flags is None else tuple(flags),
                   None if caps is None else tuple(caps))


def read_cpuinfo(text: str) -> tuple[str | None, tuple[str, ...] | None]:
    """(model name, relevant flags) from the text of /proc/cpuinfo (None where absent)."""
    model = flags = None
    for line in text.splitlines():
        key, _, value = line.partition(":")
        key = key.strip()
        if key == "model name" and model is None:
            model = value.strip()
        elif key == "flags" and flags is None:
            present = set(value.split())
            flags = tuple(f for f in RELEVANT_FLAGS if f in present)
    return model, flags


def openvino_capabilities() -> tuple[str, ...] | None:
    """OpenVINO's optimization capabilities of the CPU device; None without OpenVINO."""
    try:
        import openvino
    except ImportError:
        return None
    from tode.deploy.signal_stack import keep_signal_stack

    with keep_signal_stack():
        return tuple(openvino.Core().get_property("CPU", "OPTIMIZATION_CAPABILITIES"))


@functools.cache
def current_cpu() -> CpuInfo:
    """This machine's :class:`CpuInfo` (read once per process)."""
    try:
        model, flags = read_cpuinfo(CPUINFO.read_text(encoding="utf-8", errors="replace"))
    except OSError:
        model, flags = None, None
    return CpuInfo(model or platform.processor() or platform.machine(), flags,
                   openvino_capabilities())


def native_precisions(cpu: CpuInfo) -> tuple[str, ...]:
    """The precisions this CPU has units for: f32 always, the others as OpenVINO's
    capabilities list them (from the flags when OpenVINO is missing)."""
    if cpu.openvino_capabilities is not None:
        found = {CAPABILITY_PRECISIONS[c] for c in cpu.openvino_capabilities
                 if c in CAPABILITY_PRECISIONS}
    else:
        flags = set(cpu.flags or ())
        found = set()
        if flags & {"avx512_bf16", "amx_bf16"}:
            found.add("bf16")
        if flags & {"avx512_fp16", "amx_fp16"}:
            found.add("f16")
        if "avx2" in flags:
            found.add("int8")
    return tuple(p for p in CAPABILITY_PRECISIONS.values() if p == "f32" or p in found)


def family_key(cpu: CpuInfo) -> str | None:
    """The CPU family of a measurement: model name and relevant flags (None when the flags
    are unknown: such a row matches no CPU)."""
    if cpu.flags is None:
        return None
    return f"{cpu.model} [{' '.join(cpu.flags) or 'no relevant flags'}]"


def describe_units(cpu: CpuInfo) -> str:
    """Its relevant flags and the low-precision units it lacks, e.g. ``avx2; no bf16
    units``."""
    flags = "flags unknown" if cpu.flags is None else (" ".join(cpu.flags) or "no AVX2")
    missing = [p for p in ("bf16", "int8") if p not in native_precisions(cpu)]
    lacks = f"; no {'/'.join(missing)} units" if missing else ""
    return flags + lacks


def describe(cpu: CpuInfo) -> str:
    """One line for people: the model and what it has units for."""
    return f"{cpu.model} ({describe_units(cpu)})"
