"""The model of the commands that complete frames (``tode complete`` with files, folders
and ``--bag``, and ``tode live``), in one place: their parser with the measured modes as
its epilog (:func:`command_parser`), the flags that choose and run the model
(:func:`add_model_arguments`), the file they name (:func:`model_file`), the completer
they load in the mode chosen (:func:`load_completer`, :class:`ModelSpec` for a worker
that loads it again in the pinned mode) and the digest of what makes a run's outputs
(:func:`run_settings`). The benchmarks import these too. No torch at import.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from tode.errors import InputError

if TYPE_CHECKING:
    from tode.deploy.completer import DepthCompleter


class ModesParser(argparse.ArgumentParser):
    """An argument parser whose epilog, unless one is given, is the modes measured on this
    CPU's family and its default (:func:`tode.deploy.modes.modes_help`), worked out when
    the help is shown rather than on every run (the run works out the mode it uses
    once, :func:`tode.deploy.modes.choose_mode`)."""

    _epilog: str | None = None

    @property  # type: ignore[override]
    def epilog(self) -> str:
        """The help's closing text (the measured modes unless set)."""
        if self._epilog is None:
            from tode.deploy.modes import modes_help

            self._epilog = modes_help()
        return self._epilog

    @epilog.setter
    def epilog(self, value: str | None) -> None:
        self._epilog = value


def command_parser(prog: str, description: str) -> ModesParser:
    """The parser of a command that completes frames: the measured modes close its help."""
    return ModesParser(prog=prog, description=description,
                       formatter_class=argparse.RawDescriptionHelpFormatter)


def add_model_arguments(parser: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    """The options that choose and run the model (``--checkpoint``, ``--policy``,
    ``--upsample``, ``--engine``, ``--onnx``, ``--precision``, ``--device``, ``--threads``),
    shared by ``tode complete`` (files and ``--bag``) and ``tode live``;
    :func:`load_completer` reads them."""
    from tode.deploy.modes import DEFAULT_CUDA_MODE
    from tode.deploy.policies import DEFAULT_MASK_HEAD_POLICY, DEFAULT_POLICY, POLICIES
    from tode.deploy.runners import (
        checkpoint_engines,
        engine_names,
        engines_help,
        onnx_engines,
        precision_names,
    )
    from tode.deploy.upsample import DEFAULT_UPSAMPLE, UPSAMPLERS
    from tode.pretrained import BUNDLED, DEFAULT_PRETRAINED, list_pretrained

    bundled = "; ".join(f"{name}: {BUNDLED[name][1]}" for name in list_pretrained())
    parser.add_argument("--checkpoint", type=str, default=None, metavar="C|NAME",
                        help="a checkpoint 'tode eval' takes, an .onnx from 'tode export', or "
                        f"the name of a bundled model (default: the bundled "
                        f"{DEFAULT_PRETRAINED}). Bundled: {bundled}")
    parser.add_argument("--policy", choices=POLICIES, default=None,
                        help="what to keep from the raw depth (default: "
                        f"{DEFAULT_MASK_HEAD_POLICY} for a model with a mask head: the network "
                        "on the transparent objects it finds and where the raw depth is "
                        "missing, the raw depth exactly elsewhere, at any range; "
                        f"{DEFAULT_POLICY} for a model without one: the network everywhere, "
                        "also outside the model's depth range, where it is the network's "
                        "guess clipped to that range). auto-anchored: auto with the network's "
                        "depth first shifted onto the raw depth it keeps around the objects. "
                        "fill-missing: the raw depth wherever it is valid (> 0, any range), "
                        "the network in the holes. auto and auto-anchored need a mask head; "
                        "fill-mask needs --mask")
    parser.add_argument("--upsample", choices=UPSAMPLERS, default=DEFAULT_UPSAMPLE,
                        help="how the network's output is enlarged to the capture's size "
                        f"(default {DEFAULT_UPSAMPLE}: bilinear, then a guided filter on the "
                        "colour image that moves depth steps onto colour edges; bilinear: "
                        "the bilinear resize alone)")
    parser.add_argument("--engine", choices=engine_names(), default=None,
                        help="default: the fastest accuracy-preserving mode this CPU runs "
                        f"(below; {DEFAULT_CUDA_MODE.engine} with --device cuda). "
                        f"{engines_help()}. The ONNX engines run an .onnx (--checkpoint or "
                        "--onnx; else the checkpoint is exported once and cached)")
    parser.add_argument("--onnx", type=Path, help=f"ONNX file for the {' / '.join(onnx_engines())} "
                        "engines when --checkpoint is not one")
    parser.add_argument("--precision", choices=precision_names(), default=None,
                        help="compute precision (default: the default mode's without --engine, "
                        "else f32), one the engine supports (see --engine); the measured cost "
                        "of each mode is below")
    parser.add_argument("--device", default="cpu",
                        help=f"torch device ({' / '.join(checkpoint_engines())} engine)")
    parser.add_argument("--threads", type=int, default=None, help="CPU threads")


def model_file(args: argparse.Namespace) -> Path:
    """The checkpoint file that ``--checkpoint`` names: a file, a bundled model's name, or
    (unset) the bundled default (:func:`tode.pretrained.checkpoint_path`)."""
    from tode.pretrained import checkpoint_path, pretrained_path

    return pretrained_path() if args.checkpoint is None else checkpoint_path(args.checkpoint)


def load_completer(args: argparse.Namespace, prog: str, batch_size: int | None = None,
                   notes: list[str] | None = None) -> DepthCompleter:
    """The :class:`~tode.deploy.completer.DepthCompleter` that the options of
    :func:`add_model_arguments` ask for: without ``--checkpoint`` (or with a bundled
    model's name) the bundled model, ``batch_size`` frames per forward pass (None:
    :data:`~tode.deploy.completer.DEFAULT_BATCH_SIZE`). One stderr line after ``prog``
    names the bundled model (when one is used) and the mode
    (:attr:`~tode.deploy.completer.DepthCompleter.mode_description`), unless
    the user named the mode and it computes in the precision asked for; with ``notes``
    the line is appended there instead (for the caller to print once the inputs are
    checked, so that a bad input stays a one-line error)."""
    from tode.deploy.completer import DEFAULT_BATCH_SIZE, DepthCompleter
    from tode.deploy.runners import ENGINE_REGISTRY
    from tode.pretrained import DEFAULT_PRETRAINED

    name = args.checkpoint or DEFAULT_PRETRAINED
    checkpoint = model_file(args)
    bundled = ""
    if checkpoint != Path(name):
        bundled = (f"using the bundled model {name} ({checkpoint.name}; --checkpoint to "
                   "choose another); ")
    completer = DepthCompleter.from_checkpoint(
        checkpoint, args.device, engine=args.engine, precision=args.precision,
        policy=args.policy, threads=args.threads, onnx=args.onnx,
        batch_size=batch_size or DEFAULT_BATCH_SIZE,
        upsample=args.upsample)
    choice = completer.mode_choice
    assert choice is not None  # from_checkpoint sets it
    set_threads = ENGINE_REGISTRY[choice.mode.engine].set_threads
    if args.threads and set_threads is not None:  # the other engines' runners take theirs
        set_threads(args.threads)
    ran = getattr(completer.runner, "precision_ran", choice.mode.precision)
    if bundled or choice.reason or ran != choice.mode.precision:  # named and got: quiet
        line = f"{prog}: {bundled}{completer.mode_description}"
        if notes is None:
            print(line, file=sys.stderr)
        else:
            notes.append(line)
    return completer


@dataclass(frozen=True)
class ModelSpec:
    """The model of a run as every worker of ``--executor ray`` loads it: the checkpoint
    file, the mode the driver pinned (``engine-precision``) and what the driver's engine
    computes in, and the model options of :func:`add_model_arguments`."""

    checkpoint: Path
    device: str
    mode: str
    precision_ran: str
    policy: str | None
    threads: int | None
    onnx: Path | None
    batch_size: int
    upsample: str

    @classmethod
    def of(cls, args: argparse.Namespace, completer: DepthCompleter) -> ModelSpec:
        """The spec of the model ``completer`` that the options ``args`` loaded
        (:func:`load_completer`), pinned to the mode it runs."""
        choice = completer.mode_choice
        assert choice is not None  # from_checkpoint sets it
        mode = choice.mode
        return cls(model_file(args), args.device, mode.name,
                   getattr(completer.runner, "precision_ran", mode.precision), args.policy,
                   args.threads, args.onnx, completer.batch_size, completer.upsample)

    def load(self) -> DepthCompleter:
        """The completer, in the pinned mode; InputError when this machine's engine
        computes in another precision than the driver's (the record would not say what
        made the outputs)."""
        import socket

        from tode.deploy.completer import DepthCompleter

        completer = DepthCompleter.from_checkpoint(
            self.checkpoint, self.device, mode=self.mode, policy=self.policy,  # type: ignore[arg-type]
            threads=self.threads, onnx=self.onnx, batch_size=self.batch_size,
            upsample=self.upsample)  # type: ignore[arg-type]
        ran = getattr(completer.runner, "precision_ran", None)
        if ran != self.precision_ran:
            raise InputError(f"{socket.gethostname()}: mode {self.mode} computes in {ran} "
                             f"here but in {self.precision_ran} where tode complete runs: "
                             "give --engine/--precision that every node computes alike")
        return completer


def run_settings(args: argparse.Namespace, completer: DepthCompleter,
                 intrinsics: Path | None) -> str:
    """The digest of what makes ``tode complete``'s outputs
    (:func:`tode.deploy.outputs.settings_digest`): the model file, its mode and options,
    the reading rules and the outputs asked for."""
    from tode.deploy.cache import file_digest
    from tode.deploy.outputs import settings_digest

    runner = completer.runner
    model = model_file(args)
    return settings_digest({
        "model": file_digest(model) if model.is_file() else str(model),
        "onnx": file_digest(args.onnx) if args.onnx else None,
        "runner": type(runner).__name__, "precision": getattr(runner, "precision_ran", None),
        "preprocessing": completer.preprocessing.to_dict(), "policy": completer.policy,
        "upsample": completer.upsample, "depth_scale": args.depth_scale,
        "nan_as_missing": args.nan_as_missing, "exr": args.exr, "npy": args.npy,
        "viz": not args.no_viz,
        "intrinsics": file_digest(intrinsics) if intrinsics is not None else None})
