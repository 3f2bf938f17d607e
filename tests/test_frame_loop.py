"""The one frame loop (tode.deploy.loop.complete_frames): a stand-in source and sink show
its error policy, its end and its stages; ``tode complete`` (files and ``--bag``) and
``tode live`` are shown to run through it; and the packages import without a circle
(tode.deploy never imports tode.robots at module level; tode.robots imports no command
module of tode.deploy)."""

from __future__ import annotations

import ast
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from robots_fixtures import ConstantRunner, frames, make_recording, write_bag

from tode.cli import main as tode_main
from tode.cli_args import EXIT_OK
from tode.deploy.completer import DepthCompleter
from tode.deploy.loop import (
    COMPLETE_STAGE,
    NETWORK_STAGE,
    FrameFailure,
    Progress,
    SourceFrame,
    StageTimer,
    complete_frames,
)
from tode.errors import InputError

SRC = Path(__file__).resolve().parents[1] / "src" / "tode"
H, W = 24, 32


def _frame(index: int, depth_m: float = 1.0) -> SourceFrame:
    rgb = np.full((H, W, 3), 40 * index, np.uint8)
    depth = np.full((H, W), depth_m, np.float32)
    return SourceFrame(f"f{index}", f"frame {index}", rgb, depth, 1000.0, index=index)


class ListSource:
    """A stand-in source: the items given, and the stage ``"list"``."""

    stage = "list"

    def __init__(self, items: list) -> None:
        self.items = items

    def __iter__(self):
        yield from self.items


class RecordingSink:
    """A stand-in sink: what it was given, and whether it was closed or discarded."""

    stage = "record"

    def __init__(self) -> None:
        self.written: list[tuple[str, float]] = []
        self.ended = ""

    def write(self, frame: SourceFrame, completion) -> None:
        self.written.append((frame.name, float(completion.depth.mean())))

    def close(self) -> None:
        self.ended = "closed"

    def discard(self) -> None:
        self.ended = "discarded"


def _completer() -> DepthCompleter:
    return DepthCompleter(ConstantRunner(), (16, 12), (0.1, 5.0))


def test_frames_reach_every_sink_in_order_with_the_stages_timed() -> None:
    sinks = [RecordingSink(), RecordingSink()]
    timer = StageTimer()
    result = complete_frames(_completer(), ListSource([_frame(i) for i in range(3)]), sinks,
                             timer=timer)
    assert result.done == 3 and result.failed == [] and timer.frames == 3
    for sink in sinks:
        assert [name for name, _ in sink.written] == ["f0", "f1", "f2"]
        assert sink.ended == "closed"
    assert {"list", COMPLETE_STAGE, NETWORK_STAGE, "record"} <= set(timer.seconds)
    assert timer.within[NETWORK_STAGE] == COMPLETE_STAGE


class SlowSink(RecordingSink):
    """A sink that takes ``seconds`` a frame."""

    def __init__(self, seconds: float) -> None:
        super().__init__()
        self.seconds = seconds

    def write(self, frame: SourceFrame, completion) -> None:
        time.sleep(self.seconds)
        super().write(frame, completion)


@pytest.mark.parametrize("overlap", [False, True])
def test_each_frames_latency_runs_from_when_it_came_in_to_its_sinks(overlap) -> None:
    from dataclasses import replace

    # frames a camera received 0.3 s before the loop takes them, and frames of a source
    # without that moment (the latency starts when the loop takes them)
    early = [replace(_frame(i), received_s=time.perf_counter() - 0.3) for i in range(3)]
    timer = StageTimer()
    complete_frames(_completer(), ListSource(early), [SlowSink(0.05)], timer=timer,
                    overlap=overlap)
    assert len(timer.latencies) == 3 and min(timer.latencies) >= 0.35
    timer = StageTimer()
    complete_frames(_completer(), ListSource([_frame(i) for i in range(3)]),
                    [SlowSink(0.05)], timer=timer, overlap=overlap)
    assert len(timer.latencies) == 3 and 0.05 <= min(timer.latencies) < 0.3
    assert timer.latency_ms(95) >= timer.latency_ms(50) >= 50
    assert "latency from frame in to written: median" in timer.summary()


def test_the_callers_completer_is_left_as_it_was() -> None:
    completer = _completer()
    runner = completer.runner
    complete_frames(completer, ListSource([_frame(0)]), [])
    assert completer.runner is runner


def test_bad_frames_raise_or_are_left_out_and_named() -> None:
    bad_depth = _frame(1, depth_m=0.0)  # no valid depth: the completer refuses it
    bad_depth.where = "b.png"
    unread = FrameFailure("f2", "frame 2", InputError("f2.png: cannot decode"))
    items = [_frame(0), bad_depth, unread, _frame(3)]
    sink = RecordingSink()
    with pytest.raises(InputError, match=r"^b\.png: depth has no valid value"):
        complete_frames(_completer(), ListSource(items), [sink])
    assert sink.ended == "discarded"
    sink, lines = RecordingSink(), []
    result = complete_frames(_completer(), ListSource(items), [sink],
                             skip=lambda item, err: lines.append((item.title, str(err))))
    assert [name for name, _ in sink.written] == ["f0", "f3"] and sink.ended == "closed"
    assert result.failed == ["f1: b.png: depth has no valid value (every pixel is 0: missing)",
                             "f2: f2.png: cannot decode"]
    assert [title for title, _ in lines] == ["frame 1", "frame 2"]


def test_a_failed_forward_pass_leaves_its_frames_out_and_the_loop_goes_on() -> None:
    class FailsOnce(ConstantRunner):
        calls = 0

        def __call__(self, rgb, depth):
            self.calls += 1
            if self.calls == 2:
                raise InputError("the network gave 3 output channels")
            return super().__call__(rgb, depth)

    sink = RecordingSink()
    result = complete_frames(DepthCompleter(FailsOnce(), (16, 12)),
                             ListSource([_frame(i) for i in range(3)]), [sink],
                             skip=lambda *_: None)
    assert [name for name, _ in sink.written] == ["f0", "f2"]
    assert result.failed == ["f1: the network gave 3 output channels"]


def test_the_loop_ends_at_a_limit_a_stop_flag_or_with_nothing_done() -> None:
    items = [_frame(i) for i in range(5)]
    assert complete_frames(_completer(), ListSource(items), [], limit=2).done == 2
    asked = []

    def stop() -> bool:
        asked.append(1)
        return len(asked) > 3  # after the second frame is written

    assert complete_frames(_completer(), ListSource(items), [], stop=stop).done == 2
    sink = RecordingSink()
    with pytest.raises(InputError, match="none of 1"):
        complete_frames(_completer(), ListSource([_frame(0, depth_m=0.0)]), [sink],
                        skip=lambda *_: None,
                        nothing_done=lambda failed: InputError(f"none of {len(failed)}"))
    assert sink.ended == "discarded"


def test_a_progress_bar_and_a_note_per_frame(capsys) -> None:
    result = complete_frames(_completer(), ListSource([_frame(0), _frame(1)]), [],
                             progress=Progress("testing", 2, disable=True),
                             note=lambda frame, _completion: f"note {frame.name}")
    assert result.done == 2
    assert capsys.readouterr().err.splitlines() == ["note f0", "note f1"]


@pytest.fixture
def loops(monkeypatch) -> list[str]:
    """Every call of the frame loop, by the name of its source's class; the commands load
    the stand-in network."""
    from tode.deploy import loop, model_options

    calls: list[str] = []
    real = loop.complete_frames

    def spy(completer, source, sinks, **options):
        calls.append(type(source).__name__)
        return real(completer, source, sinks, **options)

    monkeypatch.setattr(loop, "complete_frames", spy)
    monkeypatch.setattr(model_options, "load_completer",
                        lambda *_a, **_k: DepthCompleter(ConstantRunner(), (64, 48)))
    return calls


def test_the_three_commands_run_through_the_one_loop(loops, tmp_path) -> None:
    pytest.importorskip("rosbags", reason="rosbags (the 'ros' extra) is not installed")
    items = frames(1)
    rgb, depth, _ = items[0]
    cv2.imwrite(str(tmp_path / "a_Color.png"), rgb[..., ::-1])
    cv2.imwrite(str(tmp_path / "a_Depth.png"), depth)
    assert tode_main(["complete", "--rgb", str(tmp_path / "a_Color.png"), "--depth",
                      str(tmp_path / "a_Depth.png"), "--out", str(tmp_path / "files")]
                     ) == EXIT_OK
    write_bag(tmp_path / "bag", "mcap", items, extra_topic=False)
    assert tode_main(["complete", "--bag", str(tmp_path / "bag"), "--out",
                      str(tmp_path / "out.mcap")]) == EXIT_OK
    assert loops == ["FilesSource", "BagSource"]
    recording = make_recording(tmp_path / "rec.db3", items)
    assert tode_main(["live", "--from-file", str(recording), "--no-window"]) == EXIT_OK
    assert loops == ["FilesSource", "BagSource", "StreamSource"]


def _imports(path: Path) -> tuple[set[str], set[str]]:
    """The tode modules a file imports: (at module level, inside functions)."""
    tree = ast.parse(path.read_text())
    top, inner = set(), set()

    def names(node: ast.AST) -> list[str]:
        if isinstance(node, ast.Import):
            return [a.name for a in node.names]
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            return [node.module] + [f"{node.module}.{a.name}" for a in node.names]
        return []

    def walk(node: ast.AST, nested: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and ("TYPE_CHECKING" in ast.unparse(child.test)
                                              or "__main__" in ast.unparse(child.test)):
                continue  # for the type checker only, or run as a script only
            found = [n for n in names(child) if n.startswith("tode")]
            (inner if nested else top).update(found)
            walk(child, nested or isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef))

    walk(tree, False)
    return top, inner


def _module(path: Path) -> str:
    parts = path.relative_to(SRC.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def test_no_import_circle_between_deploy_and_robots() -> None:
    modules = {_module(p): _imports(p) for p in SRC.rglob("*.py")}
    known = set(modules)

    def resolve(name: str) -> str | None:  # "tode.deploy.loop.X" -> "tode.deploy.loop"
        while name and name not in known:
            name = name.rpartition(".")[0]
        return name or None

    for name, (top, inner) in modules.items():
        if name.startswith("tode.deploy"):
            assert not [m for m in top if m.startswith("tode.robots")], name
            if not name.rpartition(".")[2].startswith("cli_"):  # the command layer may
                assert not [m for m in inner if m.startswith("tode.robots")], name
        if name.startswith("tode.robots"):
            assert not [m for m in top | inner if m.startswith("tode.deploy.cli_")], name
    # the module-level imports have no cycle at all
    graph = {name: {resolve(m) for m in top} - {None, name} for name, (top, _) in
             modules.items()}
    state: dict[str, int] = {}

    def visit(node: str, path: list[str]) -> None:
        state[node] = 1
        for nxt in graph.get(node, ()):
            if state.get(nxt) == 1 and not node.startswith(nxt + "."):  # a package's own
                raise AssertionError(f"import circle: {' -> '.join([*path, node, nxt])}")
            if nxt not in state:
                visit(nxt, [*path, node])
        state[node] = 2

    for node in graph:
        if node not in state:
            visit(node, [])


def test_every_deploy_module_imports_with_tode_robots_blocked() -> None:
    names = sorted(_module(p) for p in (SRC / "deploy").glob("*.py"))
    code = ("import importlib, sys\nsys.modules['tode.robots'] = None\n"
            f"for name in {names!r}:\n    importlib.import_module(name)\n")
    subprocess.run([sys.executable, "-c", code], check=True)
