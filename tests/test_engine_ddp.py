"""DDP on CPU: `tode train` in two processes (gloo) on a fixture whose validation frame
count is odd. Each process trains on its own frames; the logged validation metrics are
those of a single-process `tode eval` of the same checkpoint, every frame counted once;
kill -9 of the whole run then `--resume auto` continues at the same global step; and the
run folder's write check does not race between processes.

The runs are subprocesses (Lightning's DDP launcher re-runs the command line, so it cannot
run inside pytest): the fresh and the killed run with Lightning's own launcher
(`trainer.devices: 2`), the resumed one with torchrun as docs/training.md gives it for
several nodes, here on one node. The output of every process is checked: the resume line
and the closing summary are printed once, by rank 0. `tode eval` under torchrun in two
processes writes exactly what one process writes, and every process ends the process
group it joined, on success (after a barrier) and on failure (without one).
"""

from __future__ import annotations

import contextlib
import csv
import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from ddp_record_frames import RECORD_DIR_VAR
from ddp_report_group import GROUP_LINE
from test_engine_fixtures import write_transcg
from test_engine_train import tiny_config

from tode.data import open_dataset
from tode.engine import cli_eval
from tode.engine.distributed import UnpaddedShardSampler, World, world_session
from tode.errors import InputError
from tode.metrics import METRIC_KEYS

WORLD_SIZE = 2
#: one frame per scene: 8 training frames (4 per process, 2 steps of batch 2 per epoch)
#: and 3 validation frames, odd, so a padding sampler would score one of them twice
TRAIN_SCENES = list(range(1, 9))
VAL_SCENES = [9, 10, 11]
BATCH_SIZE = 2
#: validation and evaluation one frame at a time and one thread per process, so the DDP
#: run and `tode eval` compute every frame's prediction with the same kernels, bit for bit
VAL_BATCH_SIZE = 1
THREADS_PER_PROCESS = 1
RUN_TIMEOUT_S = 240
KILL_AT_STEP = 3
RESUMED_STEPS = 2
POLL_S = 0.5
EXIT_WAIT_S = 30
#: longer than the 30 s torchrun gives its workers to stop before it kills them
TERMINATE_WAIT_S = 60
LOG_TAIL_CHARS = 3000
#: concurrent callers and calls each of the write-check race test
PROBERS = 4
PROBES_EACH = 200
#: seconds a probing process may take (it starts without torch)
PROBE_TIMEOUT_S = 60
TESTS_DIR = Path(__file__).parent
#: torchrun's program for `tode` that reports, per process, a process group left at exit
REPORT_GROUP = (str(TESTS_DIR / "ddp_report_group.py"),)


@pytest.fixture(scope="module")
def fixture_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_transcg(tmp_path_factory.mktemp("ddp") / "fixture",
                         {"train": TRAIN_SCENES, "test": VAL_SCENES}, frames_per_scene=1)


def ddp_config(run_dir: Path, **trainer: object) -> dict:
    """tiny_config on CPU in WORLD_SIZE processes (gloo), batch BATCH_SIZE per process."""
    config = tiny_config(run_dir, devices=WORLD_SIZE, strategy="ddp", **trainer)
    config["data"].update(batch_size=BATCH_SIZE, val_batch_size=VAL_BATCH_SIZE)
    return config


def free_port() -> int:
    """A TCP port the OS reports free on 127.0.0.1."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def run_env(fixture_root: Path, **extra: str) -> dict[str, str]:
    return {**os.environ, "TODE_FIXTURE_ROOT": str(fixture_root), "MASTER_ADDR": "127.0.0.1",
            "MASTER_PORT": str(free_port()), "OMP_NUM_THREADS": str(THREADS_PER_PROCESS),
            **extra}


def assert_no_group_left(output: str) -> None:
    """Every process of a REPORT_GROUP run said it had no process group left at exit."""
    for rank in range(WORLD_SIZE):
        line = GROUP_LINE.format(rank=rank, initialised=False)
        assert output.count(line) == 1, output[-LOG_TAIL_CHARS:]


def torchrun(*args: str, program: Sequence[str] = ("-m", "tode.cli")) -> list[str]:
    """`torchrun` of docs/training.md on one node: `tode` (or ``program``, a script that
    runs it) in WORLD_SIZE processes."""
    return [sys.executable, "-m", "torch.distributed.run", "--nnodes", "1",
            "--nproc-per-node", str(WORLD_SIZE), "--rdzv-backend", "c10d", "--rdzv-endpoint",
            f"127.0.0.1:{free_port()}", "--local-addr", "127.0.0.1", *program, *args]


@contextlib.contextmanager
def launched(command: list[str], env: dict[str, str], log: Path
             ) -> Iterator[subprocess.Popen[bytes]]:
    """The command in a session of its own, output to ``log``. On leaving, a launcher still
    running is sent SIGTERM (torchrun then stops its workers, which run in sessions of their
    own), then every process left in the session (Lightning's workers) is killed."""
    with log.open("wb") as out:
        proc = subprocess.Popen(command, env=env, stdout=out, stderr=subprocess.STDOUT,
                                start_new_session=True)
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.terminate()
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.wait(timeout=TERMINATE_WAIT_S)
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=EXIT_WAIT_S)


def run_to_end(command: list[str], env: dict[str, str], log: Path) -> str:
    """Run the command to its end (at most RUN_TIMEOUT_S); its output; fails on exit != 0."""
    with launched(command, env, log) as proc:
        try:
            code = proc.wait(timeout=RUN_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            pytest.fail(f"timed out after {RUN_TIMEOUT_S} s:\n{tail(log)}")
    assert code == 0, tail(log)
    return log.read_text(errors="replace")


def tail(log: Path) -> str:
    return log.read_text(errors="replace")[-LOG_TAIL_CHARS:]


def _ckpt(path: Path) -> dict:
    return torch.load(path, map_location="cpu", weights_only=True)


def test_ddp_shards_training_and_validation_equals_single_process_eval(
        tmp_path: Path, fixture_root: Path) -> None:
    run, frames_dir = tmp_path / "run", tmp_path / "frames"
    frames_dir.mkdir()
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text(yaml.safe_dump(ddp_config(run, epochs=1)))
    output = run_to_end(
        [sys.executable, str(TESTS_DIR / "ddp_record_frames.py"), "train", "--config",
         str(cfg), "--no-progress"],
        run_env(fixture_root, **{RECORD_DIR_VAR: str(frames_dir)}), tmp_path / "train.log")
    assert output.count("done: epoch 1, global step 2") == 1, output[-LOG_TAIL_CHARS:]
    assert not list(run.glob(".write-test*")), "write-check probe left behind"

    # (a) the processes trained on disjoint halves of the training set
    seen = {}
    for rank in range(WORLD_SIZE):
        lines = [json.loads(x) for x in (frames_dir / f"rank{rank}.jsonl").read_text()
                 .splitlines()]
        assert [(x["epoch"], x["step"]) for x in lines] == [(0, 0), (0, 1)]
        seen[rank] = [frame for x in lines for frame in x["frames"]]
    train_set = open_dataset("transcg", fixture_root, "train", camera="d435")
    every = {train_set[i]["meta"]["frame"] for i in range(len(train_set))}
    assert sorted(seen[0] + seen[1]) == sorted(every)  # each frame once, none twice

    # (b) the logged validation metrics = single-process `tode eval` of the checkpoint
    rows = list(csv.DictReader((run / "csv" / "version_0" / "metrics.csv").open()))
    (logged,) = [row for row in rows if row.get("val/rmse")]
    assert float(logged["val/frames"]) == len(VAL_SCENES)
    assert float(logged["val/empty_frames"]) == 0
    out = tmp_path / "eval"
    threads = torch.get_num_threads()
    torch.set_num_threads(THREADS_PER_PROCESS)
    try:
        assert cli_eval.main(["--checkpoint", str(run / "checkpoints" / "last.ckpt"),
                              "--dataset", f"transcg:{fixture_root}:test", "--dataset-option",
                              "camera=d435", "--protocol", "transcg", "--batch-size",
                              str(VAL_BATCH_SIZE), "--out", str(out), "--no-progress"]) == 0
    finally:
        torch.set_num_threads(threads)
    summary = json.loads((out / "metrics.json").read_text())["methods"]["last"]
    assert summary["frames"] == len(VAL_SCENES) and summary["empty_frames"] == 0
    for key in METRIC_KEYS:  # Lightning logs float32: equal at that precision
        assert float(logged[f"val/{key}"]) == float(np.float32(summary[key])), key


def test_ddp_kill_9_then_resume_auto_continues_at_the_same_global_step(
        tmp_path: Path, fixture_root: Path) -> None:
    run = tmp_path / "run"
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text(yaml.safe_dump(ddp_config(run, epochs=1000, checkpoint_every_n_steps=1)))
    last = run / "checkpoints" / "last.ckpt"
    train = ["train", "--config", str(cfg), "--no-progress"]
    log = tmp_path / "killed.log"
    # Lightning's launcher: its workers share the session, so killpg kills the whole run
    with launched([sys.executable, "-m", "tode.cli", *train], run_env(fixture_root),
                  log) as proc:
        deadline = time.monotonic() + RUN_TIMEOUT_S
        while time.monotonic() < deadline and proc.poll() is None:
            if last.is_file() and _ckpt(last)["global_step"] >= KILL_AT_STEP:
                break
            time.sleep(POLL_S)
        assert proc.poll() is None, tail(log)
        os.killpg(proc.pid, signal.SIGKILL)  # the launcher and both workers at once
        proc.wait(timeout=EXIT_WAIT_S)
    assert proc.returncode == -signal.SIGKILL
    saved = _ckpt(last)  # complete and readable although every process was killed
    step = saved["global_step"]
    assert step >= KILL_AT_STEP
    # resumed by torchrun, docs/training.md's command for several nodes, here on one
    output = run_to_end(
        torchrun(*train, "--resume", "auto", "--set", f"trainer.max_steps={step + RESUMED_STEPS}"),
        run_env(fixture_root), tmp_path / "resumed.log")
    resumed = f"resuming from {last} (epoch {saved['epoch']}, global step {step})"
    assert output.count(resumed) == 1, output[-LOG_TAIL_CHARS:]
    assert output.count(f"global step {step + RESUMED_STEPS}\n") == 1
    assert _ckpt(last)["global_step"] == step + RESUMED_STEPS


@pytest.mark.parametrize("mask_head", [False, True])
def test_eval_in_two_processes_equals_one_process_exactly(tmp_path: Path, fixture_root: Path,
                                                         mask_head: bool) -> None:
    from tode.models import build_model, save_checkpoint

    torch.manual_seed(0)
    checkpoint = tmp_path / "net.safetensors"
    save_checkpoint(build_model("tode", mask_head=mask_head), checkpoint)
    args = ["--checkpoint", str(checkpoint), "--dataset", f"transcg:{fixture_root}:test",
            "--dataset-option", "camera=d435", "--protocol", "transcg", "--batch-size",
            str(VAL_BATCH_SIZE), "--no-progress", "--report", "--report-frames",
            str(len(VAL_SCENES))]
    threads = torch.get_num_threads()
    torch.set_num_threads(THREADS_PER_PROCESS)
    try:
        assert cli_eval.main([*args, "--out", str(tmp_path / "one")]) == 0
    finally:
        torch.set_num_threads(threads)
    output = run_to_end(torchrun("eval", *args, "--out", str(tmp_path / "two"),
                                 program=REPORT_GROUP),
                        run_env(fixture_root), tmp_path / "eval.log")
    assert output.count(f"{len(VAL_SCENES)} frames by {WORLD_SIZE} processes") == 1, output
    assert_no_group_left(output)
    one, two = (json.loads((tmp_path / d / "metrics.json").read_text())["methods"]
                for d in ("one", "two"))
    assert one == two and one["net"]["frames"] == len(VAL_SCENES)
    assert ("mask_iou" in one["net"]) == mask_head  # pooled over both processes' frames
    # every frame once, in dataset order, with the same values; the report shows them all
    assert ((tmp_path / "one" / "frames.csv").read_text()
            == (tmp_path / "two" / "frames.csv").read_text())
    report = (tmp_path / "two" / "report.html").read_text()
    for i in range(len(VAL_SCENES)):
        frame = open_dataset("transcg", fixture_root, "test", camera="d435")[i]["meta"]["frame"]
        assert str(frame) in report


def test_failed_eval_under_torchrun_leaves_no_process_group_and_does_not_hang(
        tmp_path: Path, fixture_root: Path) -> None:
    # a missing dataset root: an InputError on every process after it joined the group,
    # which then ends without a barrier (the successful run is checked above)
    missing = tmp_path / "missing"
    log = tmp_path / "eval.log"
    with launched(torchrun("eval", "--fill", "raw", "--dataset", f"transcg:{missing}:test",
                           "--protocol", "transcg", "--no-progress", program=REPORT_GROUP),
                  run_env(fixture_root), log) as proc:
        try:
            code = proc.wait(timeout=RUN_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            pytest.fail(f"timed out after {RUN_TIMEOUT_S} s:\n{tail(log)}")
    output = log.read_text(errors="replace")
    assert code != 0, tail(log)
    assert output.count(f"{missing}: dataset root does not exist") == WORLD_SIZE, tail(log)
    assert_no_group_left(output)


class FakeGroup:
    """``torch.distributed``'s group calls, recorded: rank 1 of WORLD_SIZE once joined."""

    def __init__(self, initialised: bool = False) -> None:
        self.initialised = initialised
        self.calls: list[str] = []

    def is_initialized(self) -> bool:
        return self.initialised

    def init_process_group(self, backend: str) -> None:
        self.calls.append(f"init {backend}")
        self.initialised = True

    def get_rank(self) -> int:
        return 1

    def get_world_size(self) -> int:
        return WORLD_SIZE

    def barrier(self) -> None:
        self.calls.append("barrier")

    def destroy_process_group(self) -> None:
        self.calls.append("destroy")
        self.initialised = False


def _fake_group(monkeypatch: pytest.MonkeyPatch, initialised: bool = False) -> FakeGroup:
    import torch.distributed as dist

    fake = FakeGroup(initialised)
    monkeypatch.setenv("WORLD_SIZE", str(WORLD_SIZE))
    for name in ("is_initialized", "init_process_group", "get_rank", "get_world_size",
                 "barrier", "destroy_process_group"):
        monkeypatch.setattr(dist, name, getattr(fake, name))
    return fake


def test_world_session_ends_its_group_with_a_barrier_only_on_success(
        monkeypatch: pytest.MonkeyPatch) -> None:
    fake = _fake_group(monkeypatch)
    with world_session() as world:
        assert world == World(1, WORLD_SIZE) and fake.calls == ["init gloo"]
    assert fake.calls == ["init gloo", "barrier", "destroy"] and not fake.initialised
    fake.calls.clear()
    with pytest.raises(InputError, match="boom"), world_session():
        raise InputError("boom")  # the others may never reach a barrier: none
    assert fake.calls == ["init gloo", "destroy"] and not fake.initialised


def test_world_session_leaves_a_group_it_did_not_start(monkeypatch: pytest.MonkeyPatch) -> None:
    fake = _fake_group(monkeypatch, initialised=True)
    with world_session() as world:
        assert world == World(1, WORLD_SIZE)
    assert fake.calls == [] and fake.initialised
    monkeypatch.setenv("WORLD_SIZE", "1")  # alone: nothing joined, nothing ended
    fake.initialised = False
    with world_session() as world:
        assert world == World()
    assert fake.calls == []


def test_write_check_does_not_race_between_processes(tmp_path: Path) -> None:
    # several processes of one run probe the same folder at the same moment: separate
    # interpreters (as torchrun starts them), released together by a go file; plain
    # subprocesses, so that nothing is forked or spawned from this (threaded) process
    folder, go = tmp_path / "run", tmp_path / "go"
    worker = Path(__file__).with_name("write_probe_worker.py")
    workers = [subprocess.Popen([sys.executable, str(worker), str(folder), str(PROBES_EACH),
                                 str(go)]) for _ in range(PROBERS)]
    go.touch()
    codes = []
    for process in workers:
        try:
            codes.append(process.wait(PROBE_TIMEOUT_S))
        except subprocess.TimeoutExpired:  # hung: end it, and fail below
            process.kill()
            process.wait()
            codes.append(None)
    assert codes == [0] * PROBERS
    assert list(folder.iterdir()) == []


def test_unpadded_shards_hold_every_index_once() -> None:
    frames = list(range(5))
    shards = [list(UnpaddedShardSampler(frames, WORLD_SIZE, rank)) for rank in range(WORLD_SIZE)]
    assert shards == [[0, 2, 4], [1, 3]]
    assert [len(UnpaddedShardSampler(frames, WORLD_SIZE, r)) for r in range(WORLD_SIZE)] == [3, 2]
    with pytest.raises(InputError, match=r"\(1 frames\) than the number of training "
                                         r"processes \(2\)"):
        UnpaddedShardSampler([0], WORLD_SIZE, 0)


def test_a_share_smaller_than_the_batch_is_not_dropped(fixture_root: Path) -> None:
    from types import SimpleNamespace

    from tode.engine.config import config_from_dict
    from tode.engine.datamodule import TodeDataModule

    config = config_from_dict(ddp_config(Path("unused")))
    config.data.batch_size = len(TRAIN_SCENES) // WORLD_SIZE + 1  # > each process's share
    datamodule = TodeDataModule(config.data, {"fixture": fixture_root})
    datamodule.setup("fit")
    for processes, dropped in ((1, True), (WORLD_SIZE, False)):
        datamodule.trainer = SimpleNamespace(world_size=processes, current_epoch=0)
        assert datamodule.train_dataloader().drop_last is dropped, processes
