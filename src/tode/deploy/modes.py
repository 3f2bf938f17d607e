"""The modes ``tode complete`` offers (an engine at a precision), what each costs in
accuracy and speed as ``benchmarks/speed.py`` measured it, and the default.

``modes.json`` (package data, beside this module) is written by ``benchmarks/speed.py``:
per mode, latency at batch 1 (at 320x240 and at the bundled model's size), the change of
masked RMSE (% of float32's) and of delta 1.05 (points) on the novel-shape synthetic set,
and whether the mode is *accuracy-preserving* (RMSE within 1%, delta 1.05 within 0.5
points). ``tode complete --help`` prints it. The default is the fastest accuracy-preserving
CPU mode of that file (``tests/test_deploy_modes.py`` holds the two equal).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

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


#: a mode is accuracy-preserving when, on the accuracy set, its masked RMSE moves by at most
#: this percentage of float32's, and its delta 1.05 by at most these points
RMSE_CHANGE_PCT = 1.0
DELTA_105_CHANGE_PT = 0.5
#: what ``tode complete`` runs on the CPU unless told otherwise
DEFAULT_MODE = Mode("openvino", "bf16")
#: ... and on a CUDA device (no CUDA mode measured yet: the exact one)
DEFAULT_CUDA_MODE = Mode("torch", "f32")


def is_accuracy_preserving(rmse_change_pct: float, delta_105_change_pt: float) -> bool:
    """Whether a mode whose masked RMSE moved by ``rmse_change_pct`` (% of float32's) and
    whose delta 1.05 moved by ``delta_105_change_pt`` (points) preserves accuracy."""
    return (abs(rmse_change_pct) <= RMSE_CHANGE_PCT
            and abs(delta_105_change_pt) <= DELTA_105_CHANGE_PT)


def measured_modes() -> dict[str, Any]:
    """``modes.json`` as a dict (``{"command", "machine", "modes": {name: record}}``);
    empty when the file is missing."""
    if not MODES_FILE.is_file():
        return {}
    return json.loads(MODES_FILE.read_text(encoding="utf-8"))


def fastest_preserving(measured: dict[str, Any]) -> str | None:
    """The name of the fastest accuracy-preserving mode at the model's size in
    ``measured`` (:func:`measured_modes`), None when none is recorded."""
    records = {n: r for n, r in measured.get("modes", {}).items() if r["accuracy_preserving"]}
    if not records:
        return None
    return min(records, key=lambda n: records[n]["own_size_latency_ms"])


def modes_help() -> str:
    """The measured modes as lines for ``tode complete --help``."""
    measured = measured_modes()
    if not measured:
        return "No measured modes (benchmarks/speed.py writes them)."
    lines = [f"Modes (--engine E --precision P), measured by `{measured['command']}` on "
             f"{measured['machine_short']} with {measured['checkpoint']}: latency per frame "
             "at the model's size; masked RMSE / delta 1.05 change on the novel-shape "
             "synthetic set:"]
    for name, r in measured["modes"].items():
        verdict = "accuracy-preserving" if r["accuracy_preserving"] else "LOSES ACCURACY"
        default = " (default)" if name == DEFAULT_MODE.name else ""
        lines.append(f"  {name:<16} {r['own_size_latency_ms']:5.0f} ms, RMSE "
                     f"{r['rmse_change_pct']:+.2f}%, delta 1.05 {r['delta_105_change_pt']:+.2f} "
                     f"pt: {verdict}{default}")
    return "\n".join(lines)
