"""The ``tode`` command line.

Each subcommand lives beside the code it drives and exposes ``main(argv) -> int``; this
module only dispatches, so ``tode --help`` stays fast (no torch import) and a newcomer
finds each command's code next to its library code.

It also turns every error into the exit codes of :mod:`tode.cli_args`: a bad input
(:class:`~tode.errors.InputError`) is one line and code 2, any other error is tode's own
(one line with its type, code 1); ``--debug`` anywhere on the command line, or
``TODE_DEBUG=1``, prints the full trace.
"""

from __future__ import annotations

import importlib
import os
import sys
import traceback

from tode.cli_args import EXIT_BAD_INPUT, EXIT_INTERNAL, EXIT_INTERRUPTED, EXIT_OK
from tode.errors import InputError, first_line

#: the global flag that prints the full trace of an error (anywhere on the command line)
DEBUG_FLAG = "--debug"
#: the environment variable that does the same (any value but empty or "0")
DEBUG_ENV = "TODE_DEBUG"
DEBUG_OFF = ("", "0")

#: subcommand -> (module holding ``main(argv) -> int``, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("tode.engine.cli_demo",
             "the main job: synthesise data, train, evaluate, report (CPU)"),
    "synth": ("tode.synth.cli_synth",
              "render a synthetic transparent-object dataset (TransCG layout); "
              "'synth preview' draws a contact sheet"),
    "data": ("tode.data.cli_data",
             "'data check --dataset KIND:ROOT[:SPLIT]' validates a dataset folder"),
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
    lines = [f"usage: tode [{DEBUG_FLAG}] <command> [options]", "",
             "Depth completion for transparent objects (TODE-Trans).", "", "commands:"]
    lines += [f"  {name:<{width}}  {help_}" for name, (_, help_) in COMMANDS.items()]
    lines += ["", "Run 'tode <command> --help' for a command's options.", "",
              "options:",
              f"  {DEBUG_FLAG}  on an error, print its full trace (or set {DEBUG_ENV}=1); "
              "taken anywhere",
              "           on the command line, before or after the command", "",
              "exit codes: 0 done; 2 bad input (a missing, corrupt or unsuitable file or "
              "camera:",
              "  one line naming it and the problem); 1 an internal error of tode (one "
              "line, or",
              f"  the full trace with {DEBUG_FLAG}); 130 interrupted (Ctrl-C)"]
    return "\n".join(lines)


def _debugging(argv: list[str]) -> tuple[bool, list[str]]:
    """Whether the full trace of an error is wanted (:data:`DEBUG_FLAG` anywhere in
    ``argv``, or :data:`DEBUG_ENV` set), and ``argv`` without the flag."""
    rest = [arg for arg in argv if arg != DEBUG_FLAG]
    return len(rest) < len(argv) or os.environ.get(DEBUG_ENV, "") not in DEBUG_OFF, rest


def _type_name(err: BaseException) -> str:
    """An exception's type as the user sees it: ``ZeroDivisionError``, or with its module
    when it is not a built-in (``onnxruntime...Fail``)."""
    kind = type(err)
    return kind.__qualname__ if kind.__module__ == "builtins" else (
        f"{kind.__module__}.{kind.__qualname__}")


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``tode`` console script; returns the exit code.

    A bad input (:class:`~tode.errors.InputError`) is one line on stderr and exit code 2;
    any other error is an internal one: one line (its type and message) and exit code 1.
    :data:`DEBUG_FLAG` or :data:`DEBUG_ENV` print the full trace of either before its
    line."""
    debug, argv = _debugging(list(sys.argv[1:] if argv is None else argv))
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
    try:
        module = importlib.import_module(COMMANDS[name][0])
        return int(module.main(rest) or 0)
    except InputError as err:
        if debug:
            traceback.print_exc()
        print(f"tode {name}: error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print(f"tode {name}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except SystemExit as err:  # argparse exits 2 on usage errors; keep its code
        return int(err.code or 0) if isinstance(err.code, int) else EXIT_BAD_INPUT
    except Exception as err:
        line = f"tode {name}: internal error: {_type_name(err)}: {first_line(err)}"
        if debug:
            traceback.print_exc()
        else:
            line += f" (run with {DEBUG_FLAG} or {DEBUG_ENV}=1 for the full trace)"
        print(line, file=sys.stderr)
        return EXIT_INTERNAL


if __name__ == "__main__":
    sys.exit(main())
