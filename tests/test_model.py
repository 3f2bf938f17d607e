"""The TODE-Trans network: size, shapes at any resolution, gradients, options, bad input."""

import pytest
import torch

from tode.models import build_model, list_models, model_options

#: 4,872,651 in the authors' module minus Swin's unused final LayerNorm(192) (2 x 192) and
#: its Linear(192, 1000) head (192 x 1000 + 1000)
EXPECTED_PARAMS = 4_872_651 - 2 * 192 - (192 * 1000 + 1000)


def _inputs(n: int, h: int, w: int) -> tuple[torch.Tensor, torch.Tensor]:
    return torch.rand(n, 3, h, w), torch.rand(n, 1, h, w) * 2


def test_parameter_count_matches_the_authors_network() -> None:
    model = build_model("tode")
    assert EXPECTED_PARAMS == 4_679_267
    assert sum(p.numel() for p in model.parameters()) == EXPECTED_PARAMS


def test_registry_lists_tode_and_rejects_unknown_names() -> None:
    assert "tode" in list_models()
    with pytest.raises(ValueError, match="unknown model"):
        build_model("no-such-net")
    with pytest.raises(ValueError, match=r"bad options.*'nonsense'.*accepted: .*pad_mode"):
        build_model("tode", nonsense=1)


@pytest.mark.parametrize("name", ["tode", "dfnet", "rgbd-fcn"])
def test_every_constructor_argument_is_an_option(name: str) -> None:
    """The builders pass ``**kwargs`` on, so each class argument is reachable by name."""
    options = {key: param.default for key, param in model_options(name).parameters.items()}
    assert options  # the class's own arguments, not the builder's bare **kwargs
    model = build_model(name, **options)
    assert model.model_config == {"name": name, **options}


def test_pad_mode_is_an_option_and_only_changes_the_padding() -> None:
    zeros = build_model("tode", pad_mode="zeros").eval()
    edges = build_model("tode").eval()
    edges.load_state_dict(zeros.state_dict())
    assert zeros.model_config == {"name": "tode", "pad_mode": "zeros"}
    with torch.no_grad():
        rgb, depth = _inputs(1, 48, 64)  # multiples of 16: nothing is padded
        assert torch.equal(zeros(rgb, depth), edges(rgb, depth))
        rgb, depth = _inputs(1, 37, 53)
        assert not torch.allclose(zeros(rgb, depth), edges(rgb, depth))
    with pytest.raises(ValueError, match="pad_mode"):
        build_model("tode", pad_mode="edge")


@pytest.mark.parametrize("hw", [(32, 32), (37, 53), (48, 64), (61, 47)])
def test_any_size_gives_same_size_nonnegative_output(hw: tuple[int, int]) -> None:
    model = build_model("tode").eval()
    rgb, depth = _inputs(2, *hw)
    with torch.no_grad():
        out = model(rgb, depth)
    assert out.shape == (2, 1, *hw)
    assert torch.isfinite(out).all() and (out >= 0).all()


def test_stage_features_have_the_documented_shapes_at_240x320() -> None:
    model = build_model("tode").eval()
    with torch.no_grad():
        feats = model.encoder(torch.rand(1, 4, 240, 320))
    assert [tuple(f.shape[1:]) for f in feats] == [(24, 120, 160), (48, 60, 80), (96, 30, 40),
                                                   (192, 15, 20)]


def test_padding_does_not_leak_between_batch_items() -> None:
    model = build_model("tode").eval()
    rgb, depth = _inputs(2, 40, 44)
    with torch.no_grad():
        both = model(rgb, depth)
        first = model(rgb[:1], depth[:1])
    torch.testing.assert_close(both[:1], first, atol=1e-5, rtol=1e-5)


def test_gradients_reach_every_parameter() -> None:
    model = build_model("tode", drop_path_rate=0.0).train()
    rgb, depth = _inputs(2, 32, 48)
    # A loss with a positive slope everywhere; the output ReLU could hide dead units, so
    # check the pre-ReLU head too by using a bias that keeps the output positive.
    with torch.no_grad():
        model.final[3].bias.fill_(1.0)
    model(rgb, depth).sum().backward()
    dead = [n for n, p in model.named_parameters() if p.grad is None or not p.grad.abs().sum()]
    assert dead == []


@pytest.mark.parametrize("options, channels", [({"inputs": "rgb"}, 3), ({"inputs": "depth"}, 1),
                                               ({"inputs": "rgbd"}, 4)])
def test_modality_ablation_sets_input_channels(options: dict, channels: int) -> None:
    model = build_model("tode", **options).eval()
    assert model.encoder.patch_embed.proj.in_channels == channels
    rgb, depth = _inputs(1, 32, 32)
    with torch.no_grad():
        base = model(rgb, depth)
        # the ignored modality must not change the output
        if options["inputs"] == "rgb":
            torch.testing.assert_close(model(rgb, depth * 0 + 5), base)
        if options["inputs"] == "depth":
            torch.testing.assert_close(model(rgb * 0, depth), base)


def test_fusion_off_changes_the_output_and_keeps_the_parameters() -> None:
    fused = build_model("tode").eval()
    plain = build_model("tode", fusion=False).eval()
    plain.load_state_dict(fused.state_dict())
    rgb, depth = _inputs(1, 32, 32)
    with torch.no_grad():
        assert not torch.allclose(fused(rgb, depth), plain(rgb, depth))


def test_official_bn_eps_is_the_channel_count() -> None:
    model = build_model("tode", bn_eps="official")
    assert model.decoder.up1.up_net[1].eps == 128
    assert model.decoder.up4.up_net[1].eps == 64
    assert model.final[1].eps == 64
    assert model.decoder.up1._net[1].eps == pytest.approx(1e-5)
    assert build_model("tode").decoder.up1.up_net[1].eps == pytest.approx(1e-5)
    with pytest.raises(ValueError, match="bn_eps"):
        build_model("tode", bn_eps="weird")


@pytest.mark.parametrize("name", ["tode", "dfnet", "rgbd-fcn"])
def test_bn_eps_means_the_same_for_every_model(name: str) -> None:
    """A number is the eps of every BatchNorm, "standard" is torch's 1e-5, in every model."""
    def eps(model: torch.nn.Module) -> set[float]:
        return {m.eps for m in model.modules() if isinstance(m, torch.nn.BatchNorm2d)}

    assert eps(build_model(name, bn_eps=1e-3)) == {1e-3}
    assert eps(build_model(name, bn_eps="standard")) == eps(build_model(name)) == {1e-5}
    for bad in (0.0, -1e-3, True, "1e-3"):
        with pytest.raises(ValueError, match="bn_eps"):
            build_model(name, bn_eps=bad)


@pytest.mark.parametrize("rgb, depth, message", [
    (torch.rand(1, 4, 32, 32), torch.rand(1, 1, 32, 32), "rgb must be"),
    (torch.rand(1, 3, 32, 32), torch.rand(1, 2, 32, 32), "depth must be"),
    (torch.rand(1, 3, 32, 32), torch.rand(1, 1, 40, 32), "differ"),
    (torch.rand(1, 3, 16, 32), torch.rand(1, 1, 16, 32), "at least"),
    (torch.randint(0, 255, (1, 3, 32, 32)), torch.rand(1, 1, 32, 32), "float"),
    (torch.rand(1, 3, 32, 32), torch.full((1, 1, 32, 32), float("nan")), "NaN"),
])
def test_bad_inputs_raise_value_errors(rgb: torch.Tensor, depth: torch.Tensor,
                                       message: str) -> None:
    model = build_model("tode").eval()
    with pytest.raises(ValueError, match=message):
        model(rgb, depth)


def test_stable_init_starts_near_init_depth_and_official_init_does_not() -> None:
    rgb, depth = _inputs(1, 48, 64)
    with torch.no_grad():
        out = build_model("tode", init_depth=0.8).eval()(rgb, depth)
        official = build_model("tode", init_depth=None).eval()(rgb, depth)
    assert (out - 0.8).abs().max() < 0.1
    assert (official - 0.8).abs().max() > 1.0


def test_residual_variant_starts_as_the_raw_depth() -> None:
    rgb, depth = _inputs(2, 37, 53)
    model = build_model("tode", residual=True).eval()
    with torch.no_grad():
        out = model(rgb, depth)
    assert out.shape == depth.shape
    assert (out - depth).abs().max() < 0.1
    assert sum(p.numel() for p in model.parameters()) == EXPECTED_PARAMS
    with pytest.raises(ValueError, match="residual"):
        build_model("tode", residual=True, inputs="rgb")
    with pytest.raises(ValueError, match="residual"):
        build_model("tode", residual="inpainted")


def test_fill_missing_depth_keeps_valid_pixels_and_fills_holes_from_their_surroundings() -> None:
    from tode.models.common import fill_missing_depth

    depth = torch.zeros(1, 1, 8, 8)
    depth[..., :4] = 1.0
    depth[..., 6:] = 2.0
    # columns 4-5 are holes. Plain push-pull (power 0), per level (valid share, mean of
    # valid): at 2x2 the right blocks hold (0.5, 2 m), at 1x1 (0.75, 4/3 m); pushing down,
    # the right 2x2 block blends 0.5 x 2 + 0.5 x 4/3 = 5/3 m, and the holes inherit that
    plain = fill_missing_depth(depth, power=0.0)
    torch.testing.assert_close(plain[..., 4:6], torch.full((1, 1, 8, 2), 5.0 / 3.0))
    # weighted by depth^-4 the 1x1 mean is (1 + 2 x 2^-4 / 2) / (1 + 2^-4 / 2) = 34/33 m, so
    # the holes get 0.5 x 2 + 0.5 x 34/33 = 50/33 m: nearer than the plain mean
    filled = fill_missing_depth(depth)
    torch.testing.assert_close(filled[..., 4:6], torch.full((1, 1, 8, 2), 50.0 / 33.0))
    assert torch.equal(filled[..., :4], depth[..., :4])
    assert torch.equal(filled[..., 6:], depth[..., 6:])
    single = torch.zeros(1, 1, 37, 53)
    single[0, 0, 20, 30] = 0.7
    torch.testing.assert_close(fill_missing_depth(single), torch.full_like(single, 0.7))
    assert fill_missing_depth(torch.zeros(2, 1, 37, 53)).abs().max() == 0


def test_filled_residual_starts_as_the_hole_filled_raw_depth() -> None:
    from tode.models.common import fill_missing_depth

    rgb, depth = _inputs(2, 37, 53)
    depth = depth.masked_fill(torch.rand(depth.shape, generator=torch.Generator().manual_seed(3))
                              < 0.4, 0.0)
    model = build_model("tode", residual="filled").eval()
    with torch.no_grad():
        out = model(rgb, depth)
    filled = fill_missing_depth(depth)
    assert (filled > 0).all()
    assert (out - filled).abs().max() < 0.1


@pytest.mark.parametrize("inputs", ["features", "features+input", "pyramid", "pyramid+input"])
@pytest.mark.parametrize("hw", [(32, 32), (37, 53)])
def test_mask_head_adds_a_logit_channel_and_leaves_the_depth_network_alone(
        hw: tuple[int, int], inputs: str) -> None:
    from tode.models import split_output

    plain = build_model("tode", residual="filled").eval()
    head = build_model("tode", residual="filled", mask_head=True,
                       mask_head_inputs=inputs).eval()
    missing, unexpected = head.load_state_dict(plain.state_dict(), strict=False)
    assert not unexpected and missing and all(k.startswith("mask_final.") for k in missing)
    rgb, depth = _inputs(2, *hw)
    with torch.no_grad():
        out = head(rgb, depth)
        ref = plain(rgb, depth)
    assert out.shape == (2, 2, *hw)
    depth_out, logit = split_output(out)
    assert logit is not None and logit.shape == (2, 1, *hw)
    torch.testing.assert_close(depth_out, ref)
    assert sum(p.numel() for p in plain.parameters()) == EXPECTED_PARAMS


def test_a_mask_head_on_the_input_reads_features_colour_depth_and_the_correction() -> None:
    """mask_head_inputs="features+input": the head's first conv reads the decoder's last
    features, the network's input (colour, raw depth) and the depth head's output before
    the residual add; recomputed here from the parts, its logit is the model's."""
    from tode.models import split_output

    torch.manual_seed(0)
    model = build_model("tode", residual="filled", mask_head=True,
                        mask_head_inputs="features+input").eval()
    plain = build_model("tode", residual="filled", mask_head=True).eval()
    assert model.mask_final[0].in_channels == plain.mask_final[0].in_channels + 4 + 1
    seen: dict[str, torch.Tensor] = {}
    model.decoder.register_forward_hook(lambda m, i, o: seen.update(features=o))
    model.final[3].register_forward_hook(lambda m, i, o: seen.update(correction=o))
    rgb, depth = _inputs(2, 32, 48)  # multiples of 16: no padding
    with torch.no_grad():
        _, logit = split_output(model(rgb, depth))
        expected = model.mask_final(torch.cat([seen["features"], rgb, depth,
                                               seen["correction"]], dim=1))
    torch.testing.assert_close(logit, expected)
    with pytest.raises(ValueError, match="mask_head_inputs must be one of"):
        build_model("tode", mask_head=True, mask_head_inputs="rgb")


@pytest.mark.parametrize("inputs", ["pyramid", "pyramid+input"])
def test_a_pyramid_mask_head_reads_the_fused_stage_features_top_down(inputs: str) -> None:
    """mask_head_inputs="pyramid": restated from its layers' weights, the logit is the
    1x1 laterals of the fused stage features summed top-down (nearest 2x), conv-BN-ReLU,
    bilinear 2x, concatenated with the decoder's features, conv-BN-ReLU, 1x1 conv;
    "pyramid+input" also concatenates its input branch (two conv-BN-ReLU on colour and
    raw depth at full size; two more, the first of stride 2, at half size) beside the
    pyramid at half size and beside the decoder's features at full size."""
    import torch.nn.functional as F

    from tode.models import split_output
    from tode.models.tode_trans import mask_logit_conv

    torch.manual_seed(0)
    model = build_model("tode", residual="filled", mask_head=True,
                        mask_head_inputs=inputs).eval()
    head = model.mask_final
    assert mask_logit_conv(model) is head.fine[3]
    assert (head.branch_full is None) == (inputs == "pyramid")
    seen: dict[str, object] = {}
    model.encoder.register_forward_hook(lambda m, i, o: seen.update(stages=list(o)))
    model.decoder.register_forward_hook(lambda m, i, o: seen.update(features=o))
    rgb, depth = _inputs(2, 32, 48)  # multiples of 16: no padding
    with torch.no_grad():
        _, logit = split_output(model(rgb, depth))
        f1, f2, f3, f4 = seen["stages"]
        f2 = model.fuse(f1, f2)
        f3 = model.fuse(f2, f3)
        f4 = model.fuse(f3, f4)

        def bn_relu(x: torch.Tensor, bn: torch.nn.BatchNorm2d) -> torch.Tensor:
            scale = bn.weight / torch.sqrt(bn.running_var + bn.eps)
            shifted = (x - bn.running_mean[:, None, None]) * scale[:, None, None]
            return torch.clamp(shifted + bn.bias[:, None, None], min=0.0)

        def conv(x: torch.Tensor, layer: torch.nn.Conv2d) -> torch.Tensor:
            return F.conv2d(x, layer.weight, layer.bias, stride=layer.stride,
                            padding=layer.padding)

        def block(x: torch.Tensor, layers: torch.nn.Sequential) -> torch.Tensor:
            for conv_bn_relu in layers:
                x = bn_relu(conv(x, conv_bn_relu[0]), conv_bn_relu[1])
            return x

        top = conv(f4, head.lateral[3])
        for level, stage in ((2, f3), (1, f2), (0, f1)):
            top = conv(stage, head.lateral[level]) + top.repeat_interleave(
                2, dim=2).repeat_interleave(2, dim=3)
        fine_in = [seen["features"]]
        if inputs == "pyramid+input":
            full = block(torch.cat([rgb, depth], dim=1), head.branch_full)
            top = torch.cat([top, block(full, head.branch_half)], dim=1)  # both at H/2
            fine_in.append(full)
        mid = F.interpolate(bn_relu(conv(top, head.mid[0]), head.mid[1]), scale_factor=2,
                            mode="bilinear", align_corners=False)
        hidden = bn_relu(conv(torch.cat([mid, *fine_in], dim=1), head.fine[0]),
                         head.fine[1])
        expected = conv(hidden, head.fine[3])
    torch.testing.assert_close(logit, expected)


def test_split_output_takes_one_or_two_channels_only() -> None:
    from tode.models import split_output

    one = torch.rand(2, 1, 8, 8)
    depth, logit = split_output(one)
    assert depth is one and logit is None
    two = torch.rand(2, 2, 8, 8)
    depth, logit = split_output(two)
    assert torch.equal(depth, two[:, :1]) and torch.equal(logit, two[:, 1:])
    with pytest.raises(ValueError, match=r"\(N,1,H,W\) or \(N,2,H,W\), got \(2, 3, 8, 8\)"):
        split_output(torch.rand(2, 3, 8, 8))


def test_a_float64_model_runs_in_float64() -> None:
    """float32_layer keeps the input's dtype outside autocast (it cast to float32 before,
    which a float64 layer refuses)."""
    model = build_model("tode", mask_head=True).double().eval()
    rgb, depth = (x.double() for x in _inputs(1, 32, 32))
    with torch.no_grad():
        out = model(rgb, depth)
    assert out.dtype == torch.float64 and out.shape == (1, 2, 32, 32)


#: a student's widths (issue #34 item 4): half-width decoder, 16-channel first stage, two
#: blocks a stage
STUDENT = {"embed_dim": 16, "depths": [2, 2, 2, 2], "num_heads": [2, 4, 8, 16],
           "decoder_channels": [64, 64, 64, 32], "head_channels": 32, "mask_head_channels": 16}


def _swin_block_params(dim: int, heads: int, window: int = 7, mlp: int = 4) -> int:
    """One Swin block's parameters: 2 LayerNorms, qkv and proj Linears, the relative
    position table ((2w-1)^2 x heads), and the MLP's two Linears."""
    return (2 * 2 * dim + (dim * 3 * dim + 3 * dim) + (dim * dim + dim)
            + (2 * window - 1) ** 2 * heads + (dim * mlp * dim + mlp * dim)
            + (mlp * dim * dim + dim))


def test_width_and_depth_options_build_the_encoder_and_decoder_they_name() -> None:
    model = build_model("tode", **STUDENT).eval()
    assert model.encoder.dims == (16, 32, 64, 128)
    assert [len(stage.blocks) for stage in model.encoder.layers] == [2, 2, 2, 2]
    # the encoder's parameters counted from the Swin definition: patch embedding (conv 2x2
    # over 4 channels + its LayerNorm), the blocks, and each patch merging (LayerNorm over 4C,
    # Linear 4C -> 2C without bias)
    dims, expected = (16, 32, 64, 128), 4 * 16 * 2 * 2 + 16 + 2 * 16
    for stage, (dim, heads) in enumerate(zip(dims, STUDENT["num_heads"], strict=True)):
        if stage:
            expected += 2 * 4 * dims[stage - 1] + 4 * dims[stage - 1] * dim
        expected += 2 * _swin_block_params(dim, heads)
    assert sum(p.numel() for p in model.encoder.parameters()) == expected
    rgb, depth = _inputs(1, 72, 100)
    with torch.no_grad():
        features = model.decoder(*model.encoder(torch.cat([rgb, depth], 1)[..., :64, :96]))
    assert features.shape == (1, 32, 64, 96)
    assert model(rgb, depth).shape == (1, 1, 72, 100)
    # the paper's widths stay the default
    assert sum(p.numel() for p in build_model("tode", embed_dim=24).parameters()) \
        == EXPECTED_PARAMS


def test_a_student_with_a_mask_head_round_trips_through_its_checkpoint(tmp_path) -> None:
    from tode.models import load_checkpoint, save_checkpoint

    model = build_model("tode", mask_head=True, mask_head_inputs="pyramid+input",
                        residual="filled-smooth", **STUDENT).eval()
    assert model.mask_final.logit_conv.in_channels == 16
    save_checkpoint(model, tmp_path / "student.safetensors")
    loaded = load_checkpoint(tmp_path / "student.safetensors")
    rgb, depth = _inputs(1, 48, 64)
    with torch.no_grad():
        assert torch.equal(model(rgb, depth), loaded(rgb, depth))


@pytest.mark.parametrize(("options", "message"), [
    ({"depths": [2, 2, 2]}, "depths must be 4 positive"),
    ({"num_heads": [3, 6, 12, 0]}, "num_heads must be 4 positive"),
    ({"decoder_channels": [64, 64, 64]}, "decoder_channels must be 4"),
    ({"embed_dim": 20}, "stage 1's 20 channels .* not divisible by its 3 heads"),
    ({"head_channels": 0}, "must be positive"),
])
def test_bad_widths_raise_one_line_value_errors(options: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        build_model("tode", **options)


@pytest.mark.parametrize("mask_head_inputs", ["pyramid+input", "features+input", "features"])
def test_head_stride_2_runs_the_heads_at_half_size_and_upsamples_their_outputs(
        mask_head_inputs: str) -> None:
    import torch.nn.functional as F

    from tode.models.common import fill_missing_depth
    from tode.models.tode_trans import mask_logit_conv

    options = {**STUDENT, "mask_head": True, "mask_head_inputs": mask_head_inputs,
               "residual": "filled"}
    model = build_model("tode", head_stride=2, **options).eval()
    full = build_model("tode", **options)
    # only the last decoder block's upsampling layer differs: a 1x1 conv in place of the
    # 2x2 transposed conv, so a full-size network's other weights load into it by shape
    differ = {k for k, v in model.state_dict().items() if full.state_dict()[k].shape != v.shape}
    assert differ == {"decoder.up4.up_net.0.weight"}
    assert model.decoder.up4.up_net[0].kernel_size == (1, 1)
    seen: dict[str, torch.Tensor] = {}
    model.final[3].register_forward_hook(lambda _m, _i, out: seen.update(depth=out))
    mask_logit_conv(model).register_forward_hook(lambda _m, _i, out: seen.update(logit=out))
    rgb, depth = _inputs(1, 72, 100)  # padded to 80x112, so the heads run at 40x56
    depth[..., 10:30, 20:50] = 0.0
    with torch.no_grad():
        out = model(rgb, depth)
    assert out.shape == (1, 2, 72, 100)
    assert seen["depth"].shape == seen["logit"].shape == (1, 1, 40, 56)

    def up(x: torch.Tensor) -> torch.Tensor:
        return F.interpolate(x, size=(80, 112), mode="bilinear")[..., :72, :100]

    expected_depth = torch.relu(up(seen["depth"]) + fill_missing_depth(depth))
    torch.testing.assert_close(out[:, :1], expected_depth)
    torch.testing.assert_close(out[:, 1:], up(seen["logit"]))


def test_head_stride_other_than_1_or_2_is_refused() -> None:
    with pytest.raises(ValueError, match=r"head_stride must be one of \(1, 2\), got 4"):
        build_model("tode", head_stride=4)
