"""The layer maths: the authors' kernel layout, the factorized layout, fused-qkv slices, conv geometry."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F
from peft import get_peft_model
from torch import nn

from peft_motion import MoSAConfig, ParallelConfig
from peft_motion.tuners.mosa.layer import Conv2d as MoSAConv2d
from peft_motion.tuners.mosa.layer import Linear as MoSALinear


def wrap(module: nn.Module, **config) -> nn.Module:
    torch.manual_seed(0)
    return get_peft_model(nn.Sequential(module), MoSAConfig(target_modules=["0"], init_weights=False, **config))


def test_kernel_layout_has_the_loralib_shapes_and_row_major_delta():
    model = wrap(nn.Conv2d(5, 7, 3, padding=1), r=2)
    layer = model.base_model.model[0]
    a, b = layer.mosa_A["default"], layer.mosa_B["default"]
    assert (tuple(a.shape), tuple(b.shape)) == ((6, 15), (21, 6))
    assert a.numel() + b.numel() == 9 * 2 * (5 + 7)
    expected = (b @ a).reshape(7, 5, 3, 3) * 0.5  # loralib: (B @ A).view(weight.shape) * lora_alpha / r
    torch.testing.assert_close(layer.get_delta_weight("default"), expected)


def test_factorized_layout_equals_a_kxk_conv_down_then_1x1_conv_up():
    model = wrap(nn.Conv2d(5, 7, 3, padding=1), r=2, conv_layout="factorized")
    layer = model.base_model.model[0]
    a, b = layer.mosa_A["default"], layer.mosa_B["default"]
    assert (tuple(a.shape), tuple(b.shape)) == ((2, 5, 3, 3), (7, 2, 1, 1))
    x = torch.randn(2, 5, 9, 9)
    base = layer.base_layer
    expected = base(x) + F.conv2d(F.conv2d(x, a, padding=1), b) * 0.5
    torch.testing.assert_close(model(x), expected, rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("layout", ["kernel", "factorized"])
def test_stride_dilation_and_padding_mode_are_respected(layout):
    conv = nn.Conv2d(4, 6, 3, stride=2, padding=2, dilation=2, padding_mode="reflect")
    model = wrap(conv, r=1, conv_layout=layout)
    x = torch.randn(2, 4, 11, 11)
    layer = model.base_model.model[0]
    reference = layer.base_layer._conv_forward(
        x, layer.base_layer.weight + layer.get_delta_weight("default"), conv.bias
    )
    torch.testing.assert_close(model(x), reference, rtol=1e-4, atol=1e-5)


def test_kernel_layout_refuses_non_square_kernels_with_advice():
    with pytest.raises(ValueError, match="factorized"):
        wrap(nn.Conv2d(4, 6, (1, 3)), r=1)


def test_fused_qkv_updates_only_the_q_and_v_slices():
    class Attention(nn.Module):
        def __init__(self):
            super().__init__()
            self.qkv = nn.Linear(8, 24)

        def forward(self, x):
            return self.qkv(x)

    torch.manual_seed(0)
    model = get_peft_model(Attention(), MoSAConfig(r=2, target_modules=["qkv"], init_weights=False))
    layer = model.base_model.model.qkv
    assert isinstance(layer, MoSALinear)
    assert tuple(layer.mosa_A["default"].shape) == (4, 8) and tuple(layer.mosa_B["default"].shape) == (16, 2)
    delta = layer.get_delta_weight("default").view(3, 8, 8)
    assert delta[0].abs().sum() > 0 and delta[2].abs().sum() > 0
    assert torch.equal(delta[1], torch.zeros(8, 8))
    x = torch.randn(5, 8)
    out, base = model(x), layer.base_layer(x)
    torch.testing.assert_close(out[:, 8:16], base[:, 8:16])
    a, b = layer.mosa_A["default"], layer.mosa_B["default"]
    torch.testing.assert_close(out[:, :8], base[:, :8] + x @ a[:2].T @ b[:8].T * 0.5)
    torch.testing.assert_close(out[:, 16:], base[:, 16:] + x @ a[2:].T @ b[8:].T * 0.5)


def test_qkv_parts_none_adapts_the_fused_layer_whole():
    module = nn.Module()
    module.qkv = nn.Linear(8, 24)
    model = get_peft_model(module, MoSAConfig(r=2, target_modules=["qkv"], qkv_parts=None))
    layer = model.base_model.model.qkv
    assert tuple(layer.mosa_B["default"].shape) == (24, 2)


def test_unmerged_kernel_forward_is_a_single_conv_and_frozen_weight_gets_no_gradient():
    model = wrap(nn.Conv2d(3, 4, 3, padding=1), r=1)
    layer = model.base_model.model[0]
    assert isinstance(layer, MoSAConv2d) and layer.foldable("default")
    model.train()
    model(torch.randn(2, 3, 8, 8)).sum().backward()
    assert layer.base_layer.weight.grad is None and layer.base_layer.bias.grad is None
    assert layer.mosa_A["default"].grad is not None and layer.mosa_B["default"].grad is not None


def test_safe_merge_refuses_a_broken_adapter():
    model = wrap(nn.Conv2d(3, 4, 3, padding=1), r=1)
    layer = model.base_model.model[0]
    with torch.no_grad():
        layer.mosa_B["default"][0, 0] = float("nan")
    before = layer.base_layer.weight.detach().clone()
    with pytest.raises(ValueError, match="NaN"):
        model.merge_adapter(safe_merge=True)
    assert torch.equal(layer.base_layer.weight, before)


@pytest.mark.parametrize("config_cls", [MoSAConfig, ParallelConfig])
def test_layers_expose_peft_feature_attributes_and_convert_to_lora(config_cls):
    from peft.tuners.lora.conversion import convert_to_lora
    from tuner_cases import TinyConv, TinyMLP

    conv = get_peft_model(TinyConv(), config_cls(target_modules=["conv1", "conv2"], init_weights=False))
    layer = conv.base_model.model.conv1
    assert (layer.in_features, layer.out_features) == (3, 6) and layer.supports_lora_conversion()
    assert conv.supports_lora_conversion()
    if config_cls is MoSAConfig:
        mlp = get_peft_model(TinyMLP(), MoSAConfig(r=2, target_modules=["lin0", "lin1"], init_weights=False))
        assert (mlp.base_model.model.lin0.in_features, mlp.base_model.model.lin0.out_features) == (8, 16)
        lora_config, state = convert_to_lora(mlp, rank=2)  # exact at the same rank for a Linear
        delta = mlp.base_model.model.lin0.get_delta_weight("default")
        a = next(v for k, v in state.items() if "lin0" in k and "lora_A" in k)
        b = next(v for k, v in state.items() if "lin0" in k and "lora_B" in k)
        torch.testing.assert_close(b @ a * lora_config.lora_alpha / lora_config.r, delta, rtol=1e-4, atol=1e-5)
