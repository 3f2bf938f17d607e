"""Import of the authors' weights, checked against an independent re-statement of their
network (tests/official_reference.py), and our safetensors round trip."""

import json
from pathlib import Path

import pytest
import torch
from official_reference import OfficialTode, randomise

from tode.cli import main as cli
from tode.data.preprocess import Preprocessing
from tode.errors import InputError
from tode.models import build_model, load_checkpoint, load_official_checkpoint, save_checkpoint
from tode.names import META_DATA, META_MODEL

#: the issue's import tolerance, metres
IMPORT_TOLERANCE = 1e-4


@pytest.fixture(scope="module")
def official(tmp_path_factory: pytest.TempPathFactory) -> tuple[OfficialTode, Path]:
    ref = randomise(OfficialTode(), seed=3).eval()
    with torch.no_grad():  # keep the output ReLU active so every pixel is compared
        ref.final[3].bias.fill_(1.0)
    path = tmp_path_factory.mktemp("ckpt") / "transcg_checkpoint.tar"
    state = {f"module.{k}": v for k, v in ref.state_dict().items()}
    torch.save({"epoch": 39, "model_state_dict": state, "loss": 0.01,
                "metrics": {"rmse": 0.013}}, path)
    return ref, path


def _inputs() -> tuple[torch.Tensor, torch.Tensor]:
    gen = torch.Generator().manual_seed(7)
    rgb = torch.rand(2, 3, 240, 320, generator=gen)
    depth = torch.rand(2, 1, 240, 320, generator=gen) * 1.5
    depth[:, :, 100:140, 100:180] = 0  # a hole, as a real transparent object leaves
    return rgb, depth


def test_reference_has_the_authors_parameter_count(official: tuple) -> None:
    ref, _ = official
    assert sum(p.numel() for p in ref.parameters()) == 4_872_651


def test_imported_weights_reproduce_the_authors_output(official: tuple) -> None:
    ref, path = official
    model = load_official_checkpoint(path)
    assert not model.training
    rgb, depth = _inputs()
    with torch.no_grad():
        expected = ref(rgb, depth)
        got = model(rgb, depth)
    assert (expected > 0).float().mean() > 0.9  # not a comparison of two zero maps
    assert (got - expected).abs().max() < IMPORT_TOLERANCE


def test_bare_state_dict_without_prefix_loads(official: tuple, tmp_path: Path) -> None:
    ref, _ = official
    path = tmp_path / "bare.pth"
    torch.save(ref.state_dict(), path)
    model = load_checkpoint(path)
    assert model.checkpoint_info["format"] == "official"
    rgb, depth = _inputs()
    with torch.no_grad():
        assert (model(rgb, depth) - ref(rgb, depth)).abs().max() < IMPORT_TOLERANCE


def test_missing_and_unexpected_keys_are_listed(official: tuple, tmp_path: Path) -> None:
    ref, _ = official
    state = dict(ref.state_dict())
    del state["final.0.weight"]
    state["decoder.extra.weight"] = torch.zeros(1)
    path = tmp_path / "broken.tar"
    torch.save({"model_state_dict": state}, path)
    with pytest.raises(InputError, match=r"missing final\.0\.weight.*unexpected decoder\.extra"):
        load_official_checkpoint(path)


def test_non_checkpoints_give_clear_errors(tmp_path: Path) -> None:
    junk = tmp_path / "junk.tar"
    junk.write_bytes(b"not a checkpoint")
    with pytest.raises(InputError, match=r"junk\.tar"):
        load_official_checkpoint(junk)
    listy = tmp_path / "list.pth"
    torch.save([1, 2, 3], listy)
    with pytest.raises(InputError, match="found list"):
        load_official_checkpoint(listy)
    with pytest.raises(InputError, match="not found"):
        load_official_checkpoint(tmp_path / "absent.tar")


def test_pickled_code_is_refused(tmp_path: Path) -> None:
    class Evil:
        def __reduce__(self) -> tuple:
            return (print, ("pwned",))

    path = tmp_path / "evil.tar"
    torch.save({"model_state_dict": {"x": torch.zeros(1)}, "payload": Evil()}, path)
    with pytest.raises(InputError, match="weights-only"):
        load_official_checkpoint(path)


def test_safetensors_round_trip_rebuilds_the_network(tmp_path: Path) -> None:
    model = build_model("tode", fusion=False).eval()
    path = tmp_path / "model.safetensors"
    recorded = Preprocessing(size=(160, 120), depth_range=(0.3, 1.5), rgb_resize="bilinear")
    save_checkpoint(model, path, recorded)
    loaded = load_checkpoint(path)
    assert loaded.model_config == {"name": "tode", "fusion": False}
    assert loaded.preprocessing == recorded
    assert "data" not in loaded.checkpoint_info  # one owner: the network
    rgb, depth = torch.rand(1, 3, 32, 32), torch.rand(1, 1, 32, 32)
    with torch.no_grad():
        torch.testing.assert_close(loaded(rgb, depth), model(rgb, depth))


def test_convert_command_writes_safetensors_matching_the_authors(official: tuple,
                                                                 tmp_path: Path) -> None:
    ref, path = official
    out = tmp_path / "ours.safetensors"
    assert cli(["convert", "--official", str(path), "--out", str(out)]) == 0
    model = load_checkpoint(out)
    assert model.model_config["bn_eps"] == "official"
    # both files record the authors' preprocessing, so they score the same
    authors = Preprocessing(size=(320, 240), depth_range=(0.0, 10.0), rgb_resize="bilinear")
    assert load_official_checkpoint(path).preprocessing == authors
    assert load_checkpoint(path).preprocessing == authors
    assert model.preprocessing == authors
    rgb, depth = _inputs()
    with torch.no_grad():
        assert (model(rgb, depth) - ref(rgb, depth)).abs().max() < IMPORT_TOLERANCE


def test_convert_command_bad_input_exits_2_without_output(tmp_path: Path,
                                                          capsys: pytest.CaptureFixture) -> None:
    bad = tmp_path / "bad.tar"
    bad.write_bytes(b"\x00" * 10)
    out = tmp_path / "out.safetensors"
    assert cli(["convert", "--official", str(bad), "--out", str(out)]) == 2
    assert not out.exists()
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.tar" in err[0]


def _write_safetensors(path: Path, model: torch.nn.Module, metadata: dict[str, str]) -> None:
    """``model``'s weights with exactly ``metadata`` (as an older tode wrote them)."""
    from safetensors.torch import save_file

    save_file({k: v.contiguous() for k, v in model.state_dict().items()}, str(path),
              metadata=metadata)


def test_load_checkpoint_sets_the_recorded_preprocessing_by_the_one_rule(
        tmp_path: Path) -> None:
    model = build_model("dfnet")
    config = json.dumps(model.model_config)
    cases = {  # the file's tode.data (None: no entry) -> the network's preprocessing
        None: Preprocessing(),
        '{"size": [64, 48], "depth_range": [0.3, 1.5]}':  # predates rgb_resize: area
            Preprocessing(size=(64, 48), depth_range=(0.3, 1.5), rgb_resize="area"),
        '{"size": [96, 72], "depth_range": [0.1, 4.0], "rgb_resize": "bilinear"}':
            Preprocessing(size=(96, 72), depth_range=(0.1, 4.0), rgb_resize="bilinear"),
    }
    for i, (data, expected) in enumerate(cases.items()):
        path = tmp_path / f"m{i}.safetensors"
        _write_safetensors(path, model, {META_MODEL: config}
                           | ({} if data is None else {META_DATA: data}))
        assert load_checkpoint(path).preprocessing == expected, data
    bad = tmp_path / "bad.safetensors"
    _write_safetensors(bad, model, {META_MODEL: config, META_DATA: '{"size": [0, 48]}'})
    with pytest.raises(InputError, match=r"bad\.safetensors: recorded preprocessing: size must"):
        load_checkpoint(bad)


def test_lightning_checkpoints_record_it_under_one_name_and_old_ones_still_load(
        tmp_path: Path) -> None:
    model = build_model("dfnet")
    state = {f"model.{k}": v for k, v in model.state_dict().items()}
    recorded = {"size": [64, 48], "depth_range": [0.3, 1.5], "rgb_resize": "bilinear"}
    for name in ("preprocessing", "data_info"):  # today's hyperparameter, and the old one
        path = tmp_path / f"{name}.ckpt"
        torch.save({"state_dict": state,
                    "hyper_parameters": {"model": model.model_config, name: recorded}}, path)
        assert load_checkpoint(path).preprocessing.to_dict() == recorded, name
    path = tmp_path / "none.ckpt"
    torch.save({"state_dict": state, "hyper_parameters": {"model": model.model_config}}, path)
    assert load_checkpoint(path).preprocessing == Preprocessing()


def test_a_built_network_carries_the_default_and_save_checkpoint_writes_its_own(
        tmp_path: Path) -> None:
    model = build_model("dfnet")
    assert model.preprocessing == Preprocessing()
    model.preprocessing = Preprocessing(size=(48, 32), depth_range=(0.2, 2.0))
    save_checkpoint(model, tmp_path / "own.safetensors")
    assert load_checkpoint(tmp_path / "own.safetensors").preprocessing == model.preprocessing
