"""The training config: a typed schema, YAML loading, ``--set`` overrides, dataset roots.

A config is a tree of dataclasses. Loading checks every key and every value's type and
raises :class:`~tode.errors.InputError` naming the dotted key (``optim.lr``) of the first
problem, so a typo never falls back silently to a default.

Datasets name their root (``root: transcg``) instead of holding a path; the path comes
from ``--root transcg=/path`` on the command line or the environment variable
``TODE_TRANSCG_ROOT`` (see :func:`resolve_roots`), so configs travel between machines.
"""

from __future__ import annotations

import dataclasses
import os
import re
import types
import typing
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from tode.cli_args import parse_key_value
from tode.data.kinds import ON_ERROR_CHOICES, kind_names
from tode.data.preprocess import Preprocessing, PreprocessingError
from tode.errors import InputError
from tode.names import (
    DEPTH_LOSSES,
    MASK_HEAD_OPTION,
    MASK_POLICY_OBJECTS,
    MASK_POLICY_REFERENCE,
)
from tode.protocols import PROTOCOLS

#: ``trainer.precision``: Lightning's precision strings for training (the inference modes of
#: ``tode complete`` are :data:`tode.deploy.runners.PRECISIONS`, another vocabulary)
TRAINER_PRECISIONS = ("32", "bf16-mixed", "16-mixed")
ROOT_NAME = re.compile(r"^[a-z][a-z0-9_]*$")
ENV_PREFIX = "TODE_"
ENV_SUFFIX = "_ROOT"
#: the command-line flags whose text this module parses (named in its errors)
OVERRIDE_FLAG = "--set"
ROOT_FLAG = "--root"


@dataclass
class DatasetConfig:
    """One dataset: its kind, the *name* of its root, a split and kind-specific options."""

    kind: str
    root: str
    split: str | None = None
    #: keyword options of the kind's reader (e.g. ``camera: d435`` for TransCG)
    options: dict[str, Any] = field(default_factory=dict)
    #: use at most this many frames (evenly spaced); None = all
    max_frames: int | None = None
    #: sampling weight when several training datasets are mixed
    weight: float = 1.0


@dataclass
class ModelConfig:
    """The network: a registry name and its builder's options."""

    name: str = "tode"
    options: dict[str, Any] = field(default_factory=dict)
    #: weights to start from (fine-tuning): a checkpoint path or a bundled model's name
    #: (``tode-synth-160``); its network must be this one, or this one without the
    #: transparency head (``mask_head``, then freshly initialised). Not used when resuming.
    init: str | None = None
    #: load from ``init`` only the tensors whose names and shapes this network shares (a
    #: narrower student started from its teacher's encoder); the others keep their fresh
    #: initialisation and one line counts both. False: ``init``'s network must be this one
    init_partial: bool = False
    #: train only these top-level submodules of the network (e.g. ``[mask_final]``, the
    #: transparency head); every other weight and BatchNorm statistic stays as ``init``
    #: left it. None (the default) trains the whole network
    train_only: list[str] | None = None


@dataclass
class LossConfig:
    """The TODE loss (see :class:`tode.losses.TodeLoss`)."""

    #: "l1" (the authors' configs), "l2" (the paper) or "rmse" (per-image RMSE)
    depth_loss: str = "l1"
    beta: float = 0.1
    #: weight of the segmentation term (BCE of the transparency logit against the mask);
    #: > 0 needs ``model.options.mask_head: true``; 0 = off
    mask_weight: float = 0.0
    #: weight of a soft Dice term beside it (masks whose positives are rare); 0 = off
    dice_weight: float = 0.0


@dataclass
class DataConfig:
    """Training and validation data and their preprocessing."""

    train: list[DatasetConfig] = field(default_factory=list)
    val: list[DatasetConfig] = field(default_factory=list)
    #: every frame's preprocessing, written in YAML as three keys of ``data``
    #: (:data:`PREPROCESSING_KEYS`): ``size`` [width, height] pixels every frame is
    #: resized to, ``depth_range`` [lo, hi] metres outside which depths are missing (in
    #: input and GT), ``rgb_resize`` "bilinear" (the authors' loaders) or "area"; a key
    #: left out takes the package default (:class:`~tode.data.preprocess.Preprocessing`)
    preprocessing: Preprocessing = field(default_factory=Preprocessing)
    #: the default training augmentation (colour jitter, noise/blur, flips)
    augment: bool = True
    #: with ``augment``, also the authors' inpaint-and-ellipse depth augmentation (on in
    #: their ClearGrasp + OOD configs; off for TransCG, as the first author advises)
    depth_augmentation: bool = False
    #: with ``augment``, the strength in [0, 1] of the photometric augmentation for
    #: synthetic-to-real training (hue, contrast, gamma, white balance, greyscale, blur,
    #: noise, JPEG, cutout; ``tode.data.transforms.PhotometricAugment``); 0 = off (paper)
    photometric: float = 0.0
    #: with ``augment``, the probability that a training frame's colour is all black
    #: (``tode.data.transforms.ColourDropout``): the depth's own cues learnt too; 0 = off
    colour_dropout: float = 0.0
    #: with ``augment``, the probability that a training frame's raw depth is all missing
    #: (``tode.data.transforms.DepthDropout``; never on a frame whose colour was dropped):
    #: the colour's own cues learnt too; 0 = off
    depth_dropout: float = 0.0
    #: with ``augment``, the probability that a training frame is cut to a 16:9 band and
    #: stretched back, as a 16:9 camera's frame is resized to the network's 4:3
    #: (``tode.data.transforms.AspectSquash``); 0 = off
    aspect_squash: float = 0.0
    #: with ``augment``, the colour moved against the depth by up to this many pixels of
    #: the network size, as in captures whose depth is not registered to the colour
    #: (``tode.data.transforms.ColourShift``); 0 = off
    colour_shift: int = 0
    #: with ``augment``, the probability of each of the raw depth's two decoupled failures
    #: (false holes on opaque surfaces, see-through readings on glass;
    #: ``tode.data.transforms.FailureSwap``) on a training frame; 0 = off
    failure_swap: float = 0.0
    #: with ``augment``, the probability that a training frame is cut to a window 1/f of
    #: its size (f up to 2) before the resize, as a nearer camera sees the objects
    #: (``tode.data.transforms.RandomZoom``); 0 = off
    zoom: float = 0.0
    batch_size: int = 16
    val_batch_size: int | None = None
    workers: int = 4
    #: what a corrupt frame does: "raise" or "skip" (logged)
    on_error: str = "raise"


@dataclass
class OptimConfig:
    """AdamW."""

    lr: float = 1e-3
    weight_decay: float = 0.05


@dataclass
class ScheduleConfig:
    """MultiStepLR, stepped once per epoch."""

    milestones: list[int] = field(default_factory=lambda: [20, 30, 35])
    gamma: float = 0.1


@dataclass
class TrainerConfig:
    """What Lightning's Trainer takes from the config."""

    epochs: int = 40
    #: stop after this many optimizer steps (None = run all epochs)
    max_steps: int | None = None
    #: also stop after this much training time, minutes (None = no limit)
    max_minutes: float | None = None
    precision: str = "32"
    accelerator: str = "auto"
    devices: int | str = "auto"
    strategy: str = "auto"
    nodes: int = 1
    gradient_clip: float | None = None
    accumulate: int = 1
    log_every_n_steps: int = 50
    #: also write last.ckpt every N optimizer steps (None = at each epoch end only)
    checkpoint_every_n_steps: int | None = None
    #: run validation every N epochs
    val_every_n_epochs: int = 1
    #: the validation score that chooses ``best.ckpt``: one of :data:`MONITORS`
    #: ("val/mask_iou" and the threshold-free average precision "val/mask_ap" need a
    #: transparency head)
    monitor: str = "val/rmse"


@dataclass
class DistillConfig:
    """Knowledge distillation: the network trained to match a teacher's outputs as well
    as the labels (:class:`tode.losses.DistillLoss`; a smaller student of a shipped
    model). Off unless ``teacher`` is set."""

    #: the teacher: a checkpoint path or a bundled model's name (``tode-synth-160-mask``);
    #: frozen, in eval mode, never saved with the student; its preprocessing must be the
    #: config's
    teacher: str | None = None
    #: weight of the depth and normal terms against the teacher's depth
    depth_weight: float = 1.0
    #: weights of the soft-target cross-entropy and soft Dice against the teacher's
    #: transparency probability (both networks need a head when > 0)
    mask_weight: float = 1.0
    dice_weight: float = 0.0
    #: weight of the usual loss against the labels (``loss``) beside them; 0 = the
    #: teacher alone
    label_weight: float = 1.0


@dataclass
class EvalConfig:
    """How validation scores the model."""

    protocol: str = "transcg"


@dataclass
class TrainConfig:
    """A whole training run."""

    #: run folder (checkpoints/, logs, config.yaml); relative paths are from the cwd
    run_dir: str = "runs/run"
    seed: int = 0
    deterministic: bool = False
    model: ModelConfig = field(default_factory=ModelConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    data: DataConfig = field(default_factory=DataConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    schedule: ScheduleConfig = field(default_factory=ScheduleConfig)
    trainer: TrainerConfig = field(default_factory=TrainerConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    distill: DistillConfig = field(default_factory=DistillConfig)


#: the validation scores ``trainer.monitor`` may name, each with the direction that is better
MONITORS: dict[str, str] = {"val/rmse": "min", "val/mask_iou": "max", "val/mask_ap": "max"}
#: the monitors that score a transparency head
MASK_MONITORS = ("val/mask_iou", "val/mask_ap")

#: the YAML keys of ``data`` that make :attr:`DataConfig.preprocessing`, with their types
PREPROCESSING_KEYS: dict[str, Any] = {"size": list[int], "depth_range": list[float],
                                      "rgb_resize": str}


def _type_name(tp: Any) -> str:
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        return " or ".join(_type_name(a) for a in typing.get_args(tp))
    if tp is type(None):
        return "null"
    origin = typing.get_origin(tp)
    if origin is not None:
        args = ", ".join(_type_name(a) for a in typing.get_args(tp))
        return f"{origin.__name__}[{args}]"
    return getattr(tp, "__name__", str(tp))


def _convert(value: Any, tp: Any, key: str) -> Any:
    """``value`` checked against (and lightly converted to) the annotation ``tp``."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in typing.get_args(tp):
            return None
        for option in typing.get_args(tp):
            if option is type(None):
                continue
            try:
                return _convert(value, option, key)
            except InputError:
                continue
        raise InputError(f"config key {key!r}: expected {_type_name(tp)}, got {value!r}")
    if dataclasses.is_dataclass(tp):
        return _build(tp, value, key)
    if origin is list:
        if not isinstance(value, list):
            raise InputError(f"config key {key!r}: expected a list, got {value!r}")
        (item_tp,) = typing.get_args(tp)
        return [_convert(v, item_tp, f"{key}[{i}]") for i, v in enumerate(value)]
    if origin is dict:
        if not isinstance(value, dict) or not all(isinstance(k, str) for k in value):
            raise InputError(f"config key {key!r}: expected a mapping, got {value!r}")
        return dict(value)
    if tp is bool:
        if isinstance(value, bool):
            return value
    elif tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
    elif tp is float:
        if isinstance(value, int | float) and not isinstance(value, bool):
            return float(value)
        if isinstance(value, str):  # YAML 1.1 reads "1e-3" (no dot) as a string
            try:
                return float(value)
            except ValueError:
                pass
    elif tp is str:
        if isinstance(value, str):
            return value
    elif tp is Any:
        return value
    raise InputError(f"config key {key!r}: expected {_type_name(tp)}, got {value!r}")


def _preprocessing(data: Mapping[str, Any], prefix: str) -> Preprocessing:
    """The :class:`Preprocessing` of a ``data`` mapping's :data:`PREPROCESSING_KEYS` (type
    errors, then the validator's, name the key)."""
    given = {key: _convert(data[key], tp, f"{prefix}.{key}")
             for key, tp in PREPROCESSING_KEYS.items() if key in data}
    try:
        return Preprocessing.from_dict(given)
    except PreprocessingError as err:
        raise InputError(f"config key {prefix + '.' + err.field!r}: {err}") from None


def _spelled(items: Mapping[str, Any], name: str, keys: Iterable[str]) -> dict[str, Any]:
    """``items`` with the entry ``name`` replaced, in place, by one entry per key of
    ``keys`` holding the same value."""
    spelled: dict[str, Any] = {}
    for item, value in items.items():
        spelled.update(dict.fromkeys(keys, value) if item == name else {item: value})
    return spelled


def _build(cls: type, data: Any, prefix: str) -> Any:
    if not isinstance(data, Mapping):
        raise InputError(f"config key {prefix or '<top>'!r}: expected a mapping, got {data!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    kwargs = {}
    if cls is DataConfig:  # its preprocessing is written as three keys of its own
        kwargs["preprocessing"] = _preprocessing(data, prefix)
        fields = _spelled(fields, "preprocessing", PREPROCESSING_KEYS)
    for key, value in data.items():
        dotted = f"{prefix}.{key}" if prefix else str(key)
        if key not in fields:
            raise InputError(f"unknown config key {dotted!r} (known here: "
                             f"{', '.join(fields)})")
        if not (cls is DataConfig and key in PREPROCESSING_KEYS):  # made above
            kwargs[key] = _convert(value, hints[key], dotted)
    for name, f in fields.items():
        if (name not in kwargs and f.default is dataclasses.MISSING
                and f.default_factory is dataclasses.MISSING):
            raise InputError(f"config key {(prefix + '.' if prefix else '') + name!r} "
                             "is required")
    return cls(**kwargs)


#: the ``data`` keys that are a strength or a probability in [0, 1], checked in this order
UNIT_INTERVAL_DATA_KEYS = ("photometric", "colour_dropout", "depth_dropout", "failure_swap",
                           "zoom", "aspect_squash")


def _validate(config: TrainConfig) -> None:
    """Checks of values (not types) that would otherwise fail deep inside training."""
    def bad(key: str, why: str) -> InputError:
        return InputError(f"config key {key!r}: {why}")

    data, trainer = config.data, config.trainer
    for group in ("train", "val"):
        for i, ds in enumerate(getattr(data, group)):
            if ds.kind not in kind_names():
                raise bad(f"data.{group}[{i}].kind", f"{ds.kind!r} is not one of "
                                                     f"{', '.join(kind_names())}")
            if not ROOT_NAME.match(ds.root):
                raise bad(f"data.{group}[{i}].root", f"{ds.root!r} must be a root name "
                          "(lower-case letters, digits, '_'), not a path; give the path "
                          f"with {ROOT_FLAG} NAME=PATH or {ENV_PREFIX}NAME{ENV_SUFFIX}")
    for key in UNIT_INTERVAL_DATA_KEYS:
        value = getattr(data, key)
        if not 0.0 <= value <= 1.0:
            raise bad(f"data.{key}", f"{value} is not in [0, 1]")
    if data.colour_shift < 0:
        raise bad("data.colour_shift", f"{data.colour_shift} is not >= 0 pixels")
    if trainer.precision not in TRAINER_PRECISIONS:
        raise bad("trainer.precision", f"{trainer.precision!r} is not one of "
                                       f"{', '.join(TRAINER_PRECISIONS)}")
    if config.eval.protocol not in PROTOCOLS:
        raise bad("eval.protocol", f"{config.eval.protocol!r} is not one of "
                                   f"{', '.join(PROTOCOLS)}")
    if config.loss.depth_loss not in DEPTH_LOSSES:
        raise bad("loss.depth_loss", f"{config.loss.depth_loss!r} is not one of "
                                     f"{', '.join(DEPTH_LOSSES)}")
    if data.on_error not in ON_ERROR_CHOICES:
        raise bad("data.on_error", f"{data.on_error!r} is not one of "
                                   f"{', '.join(ON_ERROR_CHOICES)}")
    positives = {"data.batch_size": data.batch_size, "trainer.epochs": trainer.epochs,
                 "trainer.nodes": trainer.nodes, "trainer.accumulate": trainer.accumulate,
                 "trainer.log_every_n_steps": trainer.log_every_n_steps,
                 "trainer.val_every_n_epochs": trainer.val_every_n_epochs}
    for key, value in positives.items():
        if value < 1:
            raise bad(key, f"must be >= 1, got {value}")
    if data.workers < 0:
        raise bad("data.workers", f"must be >= 0, got {data.workers}")
    if config.optim.lr <= 0:
        raise bad("optim.lr", f"must be > 0, got {config.optim.lr}")
    mask_head = config.model.options.get(MASK_HEAD_OPTION, False)
    if not isinstance(mask_head, bool):
        raise bad(f"model.options.{MASK_HEAD_OPTION}", f"expected bool, got {mask_head!r}")
    if not config.loss.mask_weight >= 0:
        raise bad("loss.mask_weight", f"must be >= 0, got {config.loss.mask_weight}")
    if not config.loss.dice_weight >= 0:
        raise bad("loss.dice_weight", f"must be >= 0, got {config.loss.dice_weight}")
    for key in ("mask_weight", "dice_weight"):
        weight = getattr(config.loss, key)
        if weight > 0 and not mask_head:
            raise bad(f"loss.{key}", f"{weight} trains a transparency head, but the model "
                      f"has none (set model.options.{MASK_HEAD_OPTION}: true)")
    if trainer.monitor not in MONITORS:
        raise bad("trainer.monitor", f"{trainer.monitor!r} is not one of {', '.join(MONITORS)}")
    if trainer.monitor in MASK_MONITORS and not mask_head:
        raise bad("trainer.monitor", f"{trainer.monitor!r} scores a transparency head, but the "
                  f"model has none (set model.options.{MASK_HEAD_OPTION}: true)")
    if (config.loss.mask_weight > 0 or config.loss.dice_weight > 0
            or trainer.monitor in MASK_MONITORS):
        _check_object_masks(config.data, bad)
    _check_distill(config.distill, mask_head, bad)
    if config.model.init_partial and config.model.init is None:
        raise bad("model.init_partial", "is true without model.init: name the checkpoint to "
                  "load the shared tensors from")
    if config.model.train_only is not None and not config.model.train_only:
        raise bad("model.train_only", "is empty: name the submodules to train, or leave "
                  "the key out to train the whole network")


def _check_distill(distill: DistillConfig, mask_head: bool,
                   bad: Callable[[str, str], InputError]) -> None:
    """The distillation weights: non-negative, one of them on, mask terms only with a head."""
    weights = {key: getattr(distill, key) for key in
               ("depth_weight", "mask_weight", "dice_weight", "label_weight")}
    for key, weight in weights.items():
        if not weight >= 0:
            raise bad(f"distill.{key}", f"must be >= 0, got {weight}")
    if distill.teacher is None:
        return
    if not any(weights.values()):
        raise bad("distill", "every weight is 0: nothing would be trained")
    for key in ("mask_weight", "dice_weight"):
        if weights[key] > 0 and not mask_head:
            raise bad(f"distill.{key}", f"{weights[key]} trains a transparency head, but "
                      f"the model has none (set model.options.{MASK_HEAD_OPTION}: true, or "
                      f"distill.{key}: 0)")


def _check_object_masks(data: DataConfig, bad: Callable[[str, str], InputError]) -> None:
    """Refuse a TransCG dataset read with the reference mask rule where a transparency head
    is trained or scored: that rule's isolated-scene masks are the whole frame, not the
    object, and would teach (or score) the head that everything is transparent."""
    for group in ("train", "val"):
        for i, ds in enumerate(getattr(data, group)):
            policy = ds.options.get("mask_policy", MASK_POLICY_REFERENCE)
            if ds.kind == "transcg" and policy != MASK_POLICY_OBJECTS:
                raise bad(f"data.{group}[{i}].options.mask_policy",
                          f"the transparency head is trained or scored on this dataset, so it "
                          f"needs the objects' masks: set mask_policy: {MASK_POLICY_OBJECTS} "
                          f"(TransCG's {policy!r} rule marks every valid pixel of an isolated "
                          "scene as transparent)")


def config_from_dict(data: Mapping[str, Any]) -> TrainConfig:
    """A checked :class:`TrainConfig` from a plain mapping (InputError naming the key)."""
    config = _build(TrainConfig, data, "")
    _validate(config)
    return config


def parse_override(text: str) -> tuple[list[str], Any]:
    """``"optim.lr=0.001"`` -> (["optim", "lr"], 0.001); the value is parsed as YAML (the
    schema then reads YAML 1.1's string ``1e-4`` as a float)."""
    key, value = parse_key_value(text, OVERRIDE_FLAG, example="optim.lr=1e-4")
    if any(not part for part in key.split(".")):
        raise InputError(f"{OVERRIDE_FLAG} {text!r}: expected KEY=VALUE with a dotted key, "
                         "e.g. optim.lr=1e-4")
    return key.split("."), value


def apply_overrides(data: dict[str, Any], overrides: Sequence[str]) -> dict[str, Any]:
    """Apply ``--set key=value`` overrides to a raw config mapping (in place; returned).
    Intermediate mappings are created, so ``--set model.options.fusion=false`` works;
    unknown keys are caught afterwards by :func:`config_from_dict`."""
    for text in overrides:
        parts, value = parse_override(text)
        node = data
        for i, part in enumerate(parts[:-1]):
            child = node.get(part)
            if child is None:
                child = node[part] = {}
            if not isinstance(child, dict):
                raise InputError(f"{OVERRIDE_FLAG} {text!r}: {'.'.join(parts[:i + 1])!r} is not a "
                                 "mapping")
            node = child
        node[parts[-1]] = value
    return data


def load_config(path: str | os.PathLike[str], overrides: Sequence[str] = ()) -> TrainConfig:
    """Read a YAML config, apply ``--set`` overrides, check it; InputError naming the file
    or the key otherwise."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: config file not found")
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
    except (yaml.YAMLError, UnicodeDecodeError) as err:
        first = str(err).strip().splitlines()[0]
        raise InputError(f"{path}: not valid YAML ({first})") from err
    if not isinstance(data, dict):
        raise InputError(f"{path}: expected a mapping at the top level")
    try:
        return config_from_dict(apply_overrides(data, overrides))
    except InputError as err:
        raise InputError(f"{path}: {err}") from err


def config_to_dict(config: TrainConfig) -> dict[str, Any]:
    """The config as plain dicts/lists/scalars (YAML- and weights-only-checkpoint-safe), in
    the form :func:`config_from_dict` reads: the preprocessing as the three keys of
    ``data`` (:meth:`Preprocessing.to_dict`)."""
    plain = dataclasses.asdict(config)
    data: dict[str, Any] = {}
    for name, value in plain["data"].items():
        data.update(config.data.preprocessing.to_dict() if name == "preprocessing"
                    else {name: value})
    plain["data"] = data
    return plain


def env_var(name: str) -> str:
    """The environment variable holding root ``name``: ``transcg`` -> ``TODE_TRANSCG_ROOT``."""
    return f"{ENV_PREFIX}{name.upper()}{ENV_SUFFIX}"


def parse_root_args(items: Sequence[str]) -> dict[str, str]:
    """``["transcg=/data/transcg", ...]`` -> {"transcg": "/data/transcg"} (paths as given)."""
    roots = {}
    for text in items:
        name, path = parse_key_value(text, ROOT_FLAG, example="transcg=/data/transcg",
                                     yaml_value=False)
        if not ROOT_NAME.match(name) or not path:
            raise InputError(f"{ROOT_FLAG} {text!r}: expected NAME=PATH with a root name "
                             "(lower-case letters, digits, '_'), e.g. transcg=/data/transcg")
        roots[name] = path
    return roots


def resolve_roots(config: TrainConfig, given: Mapping[str, str] | None = None,
                  environ: Mapping[str, str] | None = None) -> dict[str, Path]:
    """Paths of every root the config names: ``given`` (``--root``) first, then the
    environment. Raises InputError naming each missing root and how to set it, or a root
    that is not a non-empty folder, before any training starts."""
    given = dict(given or {})
    environ = os.environ if environ is None else environ
    names = sorted({ds.root for ds in (*config.data.train, *config.data.val)})
    unused = sorted(set(given) - set(names))
    if unused:
        raise InputError(f"{ROOT_FLAG} {', '.join(unused)}: not a root this config uses "
                         f"(it uses: {', '.join(names) or 'none'})")
    roots, missing = {}, []
    for name in names:
        value = given.get(name) or environ.get(env_var(name))
        if not value:
            missing.append(f"{name} ({ROOT_FLAG} {name}=PATH or {env_var(name)})")
            continue
        path = Path(value).expanduser()
        if not path.is_dir():
            raise InputError(f"{path}: dataset root {name!r} is not a folder")
        if not any(path.iterdir()):
            raise InputError(f"{path}: dataset root {name!r} is empty")
        roots[name] = path
    if missing:
        raise InputError(f"dataset root not given: {'; '.join(missing)}")
    return roots
