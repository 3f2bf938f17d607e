"""Wall time of ``tode complete`` on one 1280x720 frame: the first run (export, compile)
and cached runs, and the stages of each.

The frame is the real D435 capture of ``../shared/real`` (1280x720). Every run is a fresh
process, as a user runs the command, pinned to ``--cores`` CPUs (default 2), with
``--threads`` (default 2) and its own cache folder (``TODE_CACHE_DIR``):

1. the first run: an empty cache (the checkpoint is exported, compiled, and both kept);
2. ``--repeats`` cached runs of the same command: min / median / max wall time;
3. the stages, in a driver process that runs the command's own functions one by one
   (imports, loading the model, reading and checking the frame, completing it, writing
   the outputs), once with an empty cache and once with the cache of the runs above.

Results go to benchmarks/results/speed/cold_start.json and BENCHMARKS.md's
``cold_start`` section. The targets: a cached run <= 2 s wall on 2 cores (issue #23), then
<= 1 s (issue #34).

    python benchmarks/cold_start.py                      # the default mode
    python benchmarks/cold_start.py --engine torch       # another mode
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
REAL = ROOT.parent / "shared" / "real" / "transcg-collector-d435"
RESULTS = ROOT / "benchmarks" / "results" / "speed" / "cold_start.json"
#: the cached run's wall-time targets of issue #23 and of issue #34, seconds
TARGETS_CACHED_S = (2.0, 1.0)
DEFAULT_REPEATS = 5

#: the stages of one ``tode complete`` run, timed in a fresh process (prints JSON)
DRIVER = r"""
import json, sys, time
t0 = time.perf_counter()
from tode.deploy import cli_complete, model_options
from tode.deploy.completer import DepthCompleter  # noqa: F401  (what the command imports)
from tode.deploy.files import PairFiles, Reader, output_paths, write_outputs
from tode.data.io import read_intrinsics
t1 = time.perf_counter()
args = cli_complete.build_parser().parse_args(sys.argv[1:])
completer = model_options.load_completer(args, "tode complete", 1)
t2 = time.perf_counter()
pair = PairFiles(args.rgb.stem, args.rgb, args.depth)
reader = Reader(read_intrinsics(args.intrinsics), args.intrinsics, None, "error")
frame = reader.read(pair)
prepared = completer.prepare_metres(frame.rgb, frame.depth, frame.K, frame.mask)
t3 = time.perf_counter()
completion = next(iter(completer.complete_prepared([prepared])))
t4 = time.perf_counter()
args.out.mkdir(parents=True, exist_ok=True)
paths = output_paths(args.out, pair.name, False, False, True, True, completion.mask is not None)
write_outputs(paths, frame.rgb, frame.write_scale, completion)
t5 = time.perf_counter()
print(json.dumps({"imports_s": t1 - t0, "load_model_s": t2 - t1, "read_check_s": t3 - t2,
                  "complete_s": t4 - t3, "write_outputs_s": t5 - t4,
                  "precision_ran": getattr(completer.runner, "precision_ran", None)}))
"""


def command_args(out: Path, threads: int, extra: list[str]) -> list[str]:
    """``tode complete``'s arguments for the D435 frame into ``out``."""
    return ["--rgb", str(REAL / "rgb.png"), "--depth", str(REAL / "depth.png"),
            "--intrinsics", str(REAL / "intrinsics.json"), "--out", str(out),
            "--threads", str(threads), *extra]


def run(argv: list[str], cache: Path, cores: int) -> tuple[float, str, str]:
    """Wall seconds of a fresh process ``argv`` with the cache folder ``cache``, pinned to
    the first ``cores`` CPUs; and its stdout and stderr. Exits on failure."""
    env = {**os.environ, "TODE_CACHE_DIR": str(cache),
           "PYTHONPATH": os.pathsep.join([str(ROOT / "src"), os.environ.get("PYTHONPATH", "")])}
    cpus = sorted(os.sched_getaffinity(0))[:cores]
    start = time.perf_counter()
    done = subprocess.run(argv, env=env, capture_output=True, text=True, check=False,
                          preexec_fn=lambda: os.sched_setaffinity(0, cpus))
    wall = time.perf_counter() - start
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(argv)} failed ({done.returncode}):\n{done.stderr}")
    return wall, done.stdout, done.stderr


def stages(args: list[str], cache: Path, cores: int) -> dict[str, Any]:
    """The stage times of one run (:data:`DRIVER`) with the cache folder ``cache``."""
    wall, out, _ = run([sys.executable, "-c", DRIVER, *args], cache, cores)
    return {"wall_s": wall, **json.loads(out.strip().splitlines()[-1])}


def summary(values: list[float]) -> dict[str, float]:
    return {"min_s": min(values), "median_s": statistics.median(values), "max_s": max(values)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cores", type=int, default=2, help="CPUs the runs are pinned to")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=DEFAULT_REPEATS,
                        help="cached runs timed")
    parser.add_argument("--engine", default=None, help="passed to tode complete")
    parser.add_argument("--precision", default=None, help="passed to tode complete")
    parser.add_argument("--out", type=Path, default=ROOT / "BENCHMARKS.md")
    parser.add_argument("--results", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    if not (REAL / "rgb.png").is_file():
        parser.error(f"{REAL}: the real D435 frame is missing")
    sys.path.insert(0, str(ROOT / "src"))
    from bench_report import command_line, update_section

    from tode.deploy.cpu import current_cpu, describe

    extra = [*(["--engine", args.engine] if args.engine else []),
             *(["--precision", args.precision] if args.precision else [])]
    tode = [sys.executable, "-m", "tode.cli", "complete"]
    with tempfile.TemporaryDirectory(prefix="tode-cold-") as folder:
        base = Path(folder)
        first_cache, cold_cache = base / "cache-first", base / "cache-stages"
        first, _, stderr = run([*tode, *command_args(base / "out0", args.threads, extra)],
                               first_cache, args.cores)
        mode_line = next((line for line in stderr.splitlines() if "mode " in line), "")
        cached = [run([*tode, *command_args(base / f"out{i + 1}", args.threads, extra)],
                      first_cache, args.cores)[0] for i in range(args.repeats)]
        stage_args = command_args(base / "stages", args.threads, extra)
        cold_stages = stages(stage_args, cold_cache, args.cores)
        warm_stages = stages(stage_args, cold_cache, args.cores)
    result = {"command": command_line(), "cpu": current_cpu().to_dict(),
              "cores": args.cores, "threads": args.threads, "mode_line": mode_line,
              "first_run_s": first, "cached_runs": summary(cached), "cached_all_s": cached,
              "stages_first": cold_stages, "stages_cached": warm_stages}
    args.results.parent.mkdir(parents=True, exist_ok=True)
    args.results.write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    c = result["cached_runs"]
    names = ("imports_s", "load_model_s", "read_check_s", "complete_s", "write_outputs_s")
    stage_rows = [f"| {label} | " + " | ".join(f"{s[k]:.2f}" for k in (*names, "wall_s")) + " |"
                  for label, s in (("first run", cold_stages), ("cached", warm_stages))]
    text = "\n".join([
        "## Cold start of `tode complete` (`benchmarks/cold_start.py`)", "",
        f"CPU: {describe(current_cpu())}; runs pinned to {args.cores} cores, --threads "
        f"{args.threads}; load average {os.getloadavg()[0]:.1f} at the end.  ",
        f"Command: `{result['command']}`; one 1280x720 frame (the real D435 capture), "
        f"outputs PNG + viz + PLY.  ",
        f"Its stderr: `{mode_line.strip()}`", "",
        f"Wall time of the whole command (a fresh process): first run (empty cache: export "
        f"and compile) {first:.2f} s; cached, {args.repeats} runs: min {c['min_s']:.2f} / "
        f"median {c['median_s']:.2f} / max {c['max_s']:.2f} s; "
        + "; ".join(f"target <= {target:g} s: "
                    f"{'met' if c['median_s'] <= target else 'NOT met'}"
                    for target in TARGETS_CACHED_S) + ".",
        "", "Stages (seconds; the command's own functions in one process each; wall includes "
        "the interpreter's start):", "",
        "| run | imports | load model | read + check | complete | write outputs | wall |",
        "|---|---:|---:|---:|---:|---:|---:|", *stage_rows])
    update_section("cold_start", text, args.out)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
