"""docs/cli.md is every command's ``--help`` as the parsers give it now
(``python -m tode.cli_docs`` writes it), and the older spellings of the renamed flags are
still read, each with one warning line naming the new flag."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from tode.cli_docs import DOC_COLUMNS, DOC_PATH, render

ROOT = Path(__file__).resolve().parents[1]


def test_the_committed_reference_is_what_the_parsers_give(monkeypatch) -> None:
    monkeypatch.setenv("COLUMNS", str(DOC_COLUMNS))
    committed = (ROOT / DOC_PATH).read_text(encoding="utf-8")
    assert committed == render(), "docs/cli.md is out of date: run python -m tode.cli_docs"


def test_the_reference_does_not_depend_on_the_terminal(monkeypatch) -> None:
    monkeypatch.setenv("COLUMNS", "40")
    narrow = render()
    monkeypatch.setenv("COLUMNS", "200")
    assert render() == narrow


def _parse(module: str, argv: list[str], builder: str = "build_parser") -> argparse.Namespace:
    import importlib

    return getattr(importlib.import_module(module), builder)().parse_args(argv)


EVAL = ["--dataset", "transcg:x", "--protocol", "transcg"]


@pytest.mark.parametrize(("module", "builder", "old", "new", "field"), [
    ("tode.engine.cli_eval", "build_parser", [*EVAL, "--model", "raw"],
     [*EVAL, "--fill", "raw"], "fill"),
    ("tode.engine.cli_eval", "build_parser", ["--fill", "raw", *EVAL, "-o", "a=1"],
     ["--fill", "raw", *EVAL, "--dataset-option", "a=1"], "dataset_option"),
    ("tode.engine.cli_train", "build_parser", ["--config", "c", "--data", "t=/d"],
     ["--config", "c", "--root", "t=/d"], "roots"),
    ("tode.engine.cli_demo", "build_parser", ["--frames", "40"], ["--total-frames", "40"],
     "total_frames"),
    ("tode.synth.cli_synth", "build_parser", ["--out", "o", "--frames", "4", "--quiet"],
     ["--out", "o", "--total-frames", "4", "--no-progress"], "total_frames"),
    ("tode.synth.cli_synth", "build_parser", ["--out", "o", "--frames", "4", "--quiet"],
     ["--out", "o", "--total-frames", "4", "--no-progress"], "no_progress"),
    ("tode.synth.cli_synth", "build_preview_parser", ["r", "--out", "s", "--frames", "3"],
     ["r", "--out", "s", "--limit", "3"], "limit"),
    ("tode.synth.cli_synth", "build_stats_parser", ["r", "--max-frames", "9"],
     ["r", "--limit", "9"], "limit"),
    ("tode.robots.cli_live", "build_parser", ["--max-frames", "5"], ["--limit", "5"], "limit"),
    ("tode.deploy.cli_quantize", "build_parser", ["c", "d", "--frames", "7"],
     ["c", "d", "--calibration-frames", "7"], "calibration_frames"),
])
def test_an_older_spelling_warns_once_and_means_the_same(
        capsys, module: str, builder: str, old: list[str], new: list[str], field: str) -> None:
    expected = getattr(_parse(module, new, builder), field)
    assert capsys.readouterr().err == ""
    assert getattr(_parse(module, old, builder), field) == expected
    lines = capsys.readouterr().err.splitlines()
    assert lines and all(" is deprecated and will be removed; use --" in line for line in lines)


def test_synth_reads_the_older_width_and_height_into_its_size(monkeypatch, capsys) -> None:
    from tode.synth import cli_synth, dataset

    seen: dict[str, int] = {}

    def fake_render(out: str, **kwargs: object) -> dict:
        seen.update(width=kwargs["width"], height=kwargs["height"])
        raise SystemExit(0)

    monkeypatch.setattr(dataset, "render_dataset", fake_render)
    with pytest.raises(SystemExit):
        cli_synth.main(["--out", "o", "--total-frames", "2", "--size", "64x48"])
    assert seen == {"width": 64, "height": 48}
    with pytest.raises(SystemExit):
        cli_synth.main(["--out", "o", "--total-frames", "2", "--width", "32"])
    assert seen == {"width": 32, "height": 240}
    assert "--width is deprecated and will be removed; use --size WxH" in capsys.readouterr().err


def test_data_check_still_reads_the_dataset_as_its_first_argument(capsys) -> None:
    from tode.data.cli_data import build_parser

    args = build_parser().parse_args(["check", "transcg:x"])
    assert (args.spec, args.dataset) == ("transcg:x", None)
    with pytest.raises(SystemExit):
        build_parser().parse_args(["check", "--dataset", "transcg:x", "transcg:y"])
    with pytest.raises(SystemExit):
        build_parser().parse_args(["check"])
