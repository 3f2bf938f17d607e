"""``tode complete --folder --shard K/N`` (tode.scale, tode.deploy.outputs): the shares are
a disjoint, deterministic cover of the frames that does not move when frames are added;
shards run one after the other or at once into one folder give, byte for byte, the folder
of one unsharded run; a shard killed mid-way leaves whole frames only and its rerun
completes just the rest; concurrent publishers lose no entry of the record."""

from __future__ import annotations

import json
import multiprocessing
import threading
from pathlib import Path

import cv2
import numpy as np
import pytest
from data_fixtures import write_random_pairs

from tode.cli import main as tode_main
from tode.cli_args import EXIT_BAD_INPUT, EXIT_INTERRUPTED, EXIT_OK, parse_shard
from tode.deploy.outputs import (
    JOURNAL_NAME,
    LOCK_NAME,
    MANIFEST_NAME,
    OutputRecord,
    file_sha256,
)
from tode.scale import select_shard, shard_of

W, H = 48, 36
FRAMES = 8
#: frames each of the concurrent publishers writes
PUBLISHED_PER_PROCESS = 25


@pytest.fixture
def inputs(tmp_path) -> Path:
    """A folder of :data:`FRAMES` pairs ``color/{id}.png`` + ``depth/{id}.png``."""
    return write_random_pairs(tmp_path / "in", FRAMES, (W, H))


def _run(*argv: object) -> tuple[int, str]:
    import contextlib
    import io

    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = tode_main(["complete", *(str(a) for a in argv)])
    return code, out.getvalue()


def _contents(folder: Path) -> dict[str, bytes]:
    """Every file of ``folder`` but the record's lock file (empty, left for later runs)."""
    return {p.name: p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file() and p.name != LOCK_NAME}


def test_the_shares_are_a_disjoint_deterministic_cover_that_stays_put() -> None:
    names = [f"frame-{i}" for i in range(300)]
    for count in (1, 2, 3, 7):
        shares = [select_shard(names, (k, count), str) for k in range(count)]
        assert sorted(n for share in shares for n in share) == sorted(names)  # a cover
        assert sum(len(s) for s in shares) == len(names)  # disjoint
        assert shares == [select_shard(names, (k, count), str) for k in range(count)]
        assert all(share for share in shares)  # 300 frames reach every share
        # a frame's share depends on its name alone: more frames move none of these
        more = [*names, *(f"new-{i}" for i in range(50))]
        for k, share in enumerate(shares):
            assert [n for n in select_shard(more, (k, count), str) if n in set(names)] == share
    # the rule is part of the interface (a job array's tasks may run different versions)
    assert [shard_of("frame-7", n) for n in (2, 3, 4)] == [1, 2, 1]
    assert parse_shard("3/4") == (3, 4)


def test_shards_one_after_the_other_and_at_once_give_the_bytes_of_one_run(
        tmp_path, inputs, network) -> None:
    whole = tmp_path / "whole"
    assert _run("--folder", inputs, "--out", whole)[0] == EXIT_OK
    expected = _contents(whole)
    assert len(json.loads(expected[MANIFEST_NAME])["files"]) == 2 * FRAMES  # depth + viz
    one_by_one = tmp_path / "one-by-one"
    counts = []
    for k in range(2):
        code, stdout = _run("--folder", inputs, "--out", one_by_one, "--shard", f"{k}/2")
        assert code == EXIT_OK and f"of share {k}/2" in stdout
        counts.append(int(stdout.split("completed ")[1].split()[0]))
    assert sum(counts) == FRAMES and min(counts) > 0
    assert _contents(one_by_one) == expected

    at_once = tmp_path / "at-once"
    shards = 3
    codes: list[int] = []
    threads = [threading.Thread(target=lambda k=k: codes.append(
        _run("--folder", inputs, "--out", at_once, "--shard", f"{k}/{shards}")[0]))
        for k in range(shards)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert codes == [EXIT_OK] * shards
    assert _contents(at_once) == expected
    assert not (at_once / JOURNAL_NAME).exists()
    assert network.frames == 3 * FRAMES


def test_a_killed_shard_leaves_whole_frames_and_its_rerun_does_the_rest(
        tmp_path, inputs, network, monkeypatch) -> None:
    from tode.deploy import files

    whole = tmp_path / "whole"
    assert _run("--folder", inputs, "--out", whole, "--shard", "0/1")[0] == EXIT_OK
    expected = _contents(whole)
    out = tmp_path / "out"
    write = files.write_outputs
    calls = []

    def dies_at_the_fourth_frame(paths, *args):
        calls.append(paths)
        if len(calls) == 4:  # half of the frame's files written, then the process dies
            cv2.imwrite(str(paths["png"]), np.zeros((H, W), np.uint16))
            raise KeyboardInterrupt
        write(paths, *args)

    monkeypatch.setattr(files, "write_outputs", dies_at_the_fourth_frame)
    assert _run("--folder", inputs, "--out", out, "--shard", "0/1")[0] == EXIT_INTERRUPTED
    monkeypatch.setattr(files, "write_outputs", write)
    left = _contents(out)
    done = {name.split("_")[0] for name in left if name.endswith("_depth.png")}
    assert len(done) == 3  # the three frames published, whole, and nothing else
    assert set(left) == {JOURNAL_NAME} | {f"{i}_{kind}.png" for i in done
                                          for kind in ("depth", "viz")}
    assert not [p for p in out.iterdir() if p.is_dir()]  # no temporary folder left
    assert {k: left[k] for k in left if k != JOURNAL_NAME} == {
        k: expected[k] for k in left if k != JOURNAL_NAME}
    before = network.frames
    code, stdout = _run("--folder", inputs, "--out", out, "--shard", "0/1")
    assert code == EXIT_OK and "3 written before" in stdout
    assert network.frames - before == FRAMES - 3  # the done frames are not completed again
    assert _contents(out) == expected
    code, stdout = _run("--folder", inputs, "--out", out, "--shard", "0/1")
    assert code == EXIT_OK and network.frames - before == FRAMES - 3  # nothing left to do
    # killed between the renames of a frame's files: recorded, one file missing
    (out / "2_viz.png").unlink()
    code, stdout = _run("--folder", inputs, "--out", out, "--shard", "0/1")
    assert code == EXIT_OK and "completed 1 frame(s)" in stdout
    assert _contents(out) == expected


def _publish(folder: Path, worker: int) -> None:
    """Publish :data:`PUBLISHED_PER_PROCESS` one-file frames into ``folder``."""
    record = OutputRecord.load(folder)
    stage = folder / f".stage-{worker}"
    stage.mkdir()
    for i in range(PUBLISHED_PER_PROCESS):
        path = stage / f"w{worker}-{i}.txt"
        path.write_text(f"{worker} {i}")
        record.publish(f"w{worker}-{i}", [path], "settings")


def test_concurrent_publishers_lose_no_entry_and_a_torn_line_is_ignored(tmp_path) -> None:
    folder = tmp_path / "out"
    folder.mkdir()
    (folder / JOURNAL_NAME).write_bytes(b'{"frame": "torn", "sett')  # a killed writer's
    context = multiprocessing.get_context("fork")
    workers = [context.Process(target=_publish, args=(folder, w)) for w in range(3)]
    for worker in workers:
        worker.start()
    for worker in workers:
        worker.join()
    assert [w.exitcode for w in workers] == [0, 0, 0]
    record = OutputRecord.load(folder)
    names = {f"w{w}-{i}.txt" for w in range(3) for i in range(PUBLISHED_PER_PROCESS)}
    assert set(record.files) == names
    assert all(record.files[n]["sha256"] == file_sha256(folder / n) for n in names)
    record.compact()
    assert not (folder / JOURNAL_NAME).exists()
    assert set(json.loads((folder / MANIFEST_NAME).read_text())["files"]) == names


def test_bad_shards_exit_2_and_an_empty_one_0(tmp_path, inputs, capsys, network) -> None:
    for argv, message in ((["--folder", inputs, "--shard", "2/2"], "need 0 <= i < N"),
                          (["--folder", inputs, "--shard", "1"], "must look like i/N"),
                          (["--rgb", inputs / "color" / "0.png", "--depth",
                            inputs / "depth" / "0.png", "--shard", "0/2"],
                           "--shard and --executor ray complete a --folder")):
        code = tode_main(["complete", *map(str, argv), "--out", str(tmp_path / "o")])
        err = capsys.readouterr().err
        assert code == EXIT_BAD_INPUT and message in err, err
    assert not (tmp_path / "o").exists() and network.frames == 0
    empty = next(k for k in range(64) if not select_shard([str(i) for i in range(FRAMES)],
                                                          (k, 64), str))
    code = tode_main(["complete", "--folder", str(inputs), "--out", str(tmp_path / "o"),
                      "--shard", f"{empty}/64"])
    assert code == EXIT_OK and "holds none of the folder's frames" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
