"""The ``tode`` command line.

Each subcommand lives beside the code it drives and exposes ``main(argv) -> int``; this
module only dispatches, so ``tode --help`` stays fast (no torch import) and a newcomer
finds each command's code next to its library code.
"""

from __future__ import annotations

import importlib
import sys
import traceback

from tode.cli_args import EXIT_BAD_INPUT, EXIT_INTERNAL, EXIT_INTERRUPTED, EXIT_OK
from tode.errors import InputError

#: subcommand -> (module holding ``main(argv) -> int``, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("tode.engine.cli_demo",
             "the main job: synthesise data, train, evaluate, report (CPU)"),
    "synth": ("tode.synth.cli_synth",
              "render a synthetic transparent-object dataset (TransCG layout); "
              "'synth preview' draws a contact sheet"),
    "data": ("tode.data.cli_data", "'data check KIND:ROOT[:SPLIT]' validates a dataset folder"),
    "train": ("tode.engine.cli_train", "train a model from a YAML config on Lightning"),
    "eval": ("tode.engine.cli_eval",
             "evaluate a checkpoint or a non-learned fill; the paper's table"),
    "complete": ("tode.deploy.cli_complete", "complete the depth of your own RGB-D captures"),
    "live": ("tode.robots.cli_live",
             "complete a RealSense camera's stream (or recording) live; show, record, log"),
    "export": ("tode.deploy.cli_export", "export a checkpoint to ONNX or TorchScript"),
    "convert": ("tode.models.cli_convert",
                "convert the authors' weights to our safetensors format"),
}


def _usage() -> str:
    width = max(len(name) for name in COMMANDS)
    lines = ["usage: tode <command> [options]", "",
             "Depth completion for transparent objects (TODE-Trans).", "", "commands:"]
    lines += [f"  {name:<{width}}  {help_}" for name, (_, help_) in COMMANDS.items()]
    lines += ["", "Run 'tode <command> --help' for a command's options."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``tode`` console script; returns the exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(_usage())
        return EXIT_OK
    if argv[0] == "--version":
        from tode import __version__

        print(f"tode {__version__}")
        return EXIT_OK
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(f"tode: error: unknown command {name!r} (choose from {', '.join(COMMANDS)})",
              file=sys.stderr)
        return EXIT_BAD_INPUT
    module = importlib.import_module(COMMANDS[name][0])
    try:
        return int(module.main(rest) or 0)
    except InputError as err:
        print(f"tode {name}: error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print(f"tode {name}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except SystemExit as err:  # argparse exits 2 on usage errors; keep its code
        return int(err.code or 0) if isinstance(err.code, int) else EXIT_BAD_INPUT
    except Exception:
        traceback.print_exc()
        return EXIT_INTERNAL


if __name__ == "__main__":
    sys.exit(main())
