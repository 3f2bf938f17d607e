"""Shared by the benchmark scripts: machine description and BENCHMARKS.md sections.

Each script owns one section of BENCHMARKS.md between ``<!-- NAME:start -->`` and
``<!-- NAME:end -->``; rerunning a script replaces only its own section.
"""

from __future__ import annotations

import os
import platform
import shlex
import sys
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parent.parent
BENCHMARKS_MD = ROOT / "BENCHMARKS.md"
#: the published numbers stay the last section of BENCHMARKS.md
LAST_SECTION = "<!-- published:start -->"
sys.path.insert(0, str(ROOT / "src"))

from tode.fileio import write_text_atomic  # noqa: E402  (after the src path is known)


def cpu_name() -> str:
    """The CPU model as /proc/cpuinfo names it (or the platform's machine type)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def cpu_details() -> str:
    """The CPU's family and model numbers (/proc/cpuinfo) and the units tode's modes
    depend on (:func:`tode.deploy.cpu.describe_units`), e.g. ``family 25 model 1, avx2;
    no bf16 units``: CPUs of one model name differ (AVX2-only and AVX-512 AMD EPYCs)."""
    from tode.deploy.cpu import CPUINFO, current_cpu, describe_units

    numbers: dict[str, str] = {}
    try:
        for line in CPUINFO.read_text(encoding="utf-8", errors="replace").splitlines():
            key, _, value = (part.strip() for part in line.partition(":"))
            numbers.setdefault(key, value)
    except OSError:
        pass
    family = (f"family {numbers['cpu family']} model {numbers['model']}, "
              if "cpu family" in numbers and "model" in numbers else "")
    return family + describe_units(current_cpu())


def machine_line(device: str = "cpu") -> str:
    """One line naming the machine, thread count, torch version and GPU (if used)."""
    parts = [f"CPU: {cpu_name()} ({os.cpu_count()} logical CPUs, torch threads "
             f"{torch.get_num_threads()}; {cpu_details()})", f"torch {torch.__version__}",
             f"load average {os.getloadavg()[0]:.1f}"]
    if device.startswith("cuda") and torch.cuda.is_available():
        parts.insert(1, f"GPU: {torch.cuda.get_device_name()}")
    return "; ".join(parts)


def command_line() -> str:
    """The command that produced the figures, as a user would type it."""
    script = Path(sys.argv[0]).resolve()
    if script.is_relative_to(ROOT):
        script = script.relative_to(ROOT)
    return shlex.join(["python", str(script), *sys.argv[1:]])


def update_section(name: str, body: str, path: Path = BENCHMARKS_MD) -> None:
    """Replace (or append) the ``name`` section of ``path`` with ``body`` (markdown)."""
    start, end = f"<!-- {name}:start -->", f"<!-- {name}:end -->"
    block = f"{start}\n{body.strip()}\n{end}"
    old = path.read_text(encoding="utf-8") if path.exists() else "# Benchmarks\n"
    if start in old and end in old:
        head, rest = old.split(start, 1)
        new = head + block + rest.split(end, 1)[1]
    elif LAST_SECTION in old:  # new sections go before the published numbers
        head, rest = old.split(LAST_SECTION, 1)
        new = head.rstrip("\n") + "\n\n" + block + "\n\n" + LAST_SECTION + rest
    else:
        new = old.rstrip("\n") + "\n\n" + block + "\n"
    write_text_atomic(path, new)
