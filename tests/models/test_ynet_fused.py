"""The inference-only fused conv + add + ReLU: the same numbers as the plain ops, used only without gradients, on
plain convolutions, and never writing into its input."""

import pytest
import torch
import torch.nn.functional as F
from peft import get_peft_model
from torch import nn
from ynet_testing import make_batch, tiny_model

from peft_motion import MoSAConfig
from peft_motion.models.ynet import fused
from peft_motion.models.ynet.fused import conv_relu, plain_ops, run_layers


needs_onednn = pytest.mark.skipif(not torch.backends.mkldnn.is_available(), reason="this torch build has no oneDNN")


def _reference(conv, x, add):
    return F.relu(conv(x) if add is None else conv(x) + add)


@needs_onednn
@pytest.mark.parametrize("channels_last", [False, True])
@pytest.mark.parametrize("with_add", [False, True])
def test_fused_conv_matches_the_plain_ops_in_fp32(channels_last, with_add):
    torch.manual_seed(0)
    conv = nn.Conv2d(5, 7, 3, padding=1)
    x, add = torch.randn(2, 5, 12, 10), torch.randn(2, 7, 12, 10)
    if channels_last:
        conv, x, add = (t.to(memory_format=torch.channels_last) for t in (conv, x, add))
    with torch.no_grad():
        assert fused._fusable(conv, x, with_add=with_add) == (channels_last or not with_add)
        out = conv_relu(conv, x, add=add if with_add else None)
        torch.testing.assert_close(out, _reference(conv, x, add if with_add else None), rtol=1e-5, atol=1e-5)


@needs_onednn
@pytest.mark.parametrize("channels_last", [False, True])
def test_fused_conv_under_bf16_autocast_is_within_bf16_rounding(channels_last):
    torch.manual_seed(0)
    conv = nn.Conv2d(8, 8, 3, padding=1)
    x, add = torch.randn(2, 8, 16, 16), torch.randn(2, 8, 16, 16)
    if channels_last:
        conv, x, add = (t.to(memory_format=torch.channels_last) for t in (conv, x, add))
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
        out = conv_relu(conv, x, add=add)
        reference = _reference(conv, x, add)
    assert out.dtype == torch.bfloat16
    torch.testing.assert_close(out.float(), reference.float(), rtol=2e-2, atol=5e-2)


def test_the_plain_ops_run_where_gradients_or_a_foreign_conv_are_involved():
    conv = nn.Conv2d(3, 4, 3, padding="same")
    x = torch.randn(1, 3, 8, 8)
    with torch.no_grad():
        assert not fused._fusable(conv, x)  # a string padding
    assert not fused._fusable(nn.Conv2d(3, 4, 3, padding=1), x)  # gradients enabled

    class Wrapped(nn.Conv2d):
        pass

    with torch.no_grad():
        assert not fused._fusable(Wrapped(3, 4, 3, padding=1), x)


def test_run_layers_equals_the_sequential_and_leaves_its_input_alone():
    torch.manual_seed(0)
    layers = nn.Sequential(nn.ReLU(), nn.Conv2d(3, 4, 3, padding=1), nn.ReLU(), nn.MaxPool2d(2), nn.ReLU())
    x = torch.randn(2, 3, 8, 8)
    before = x.clone()
    with torch.no_grad():
        torch.testing.assert_close(run_layers(layers, x), layers(x), rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(x, before, rtol=0, atol=0)


def test_plain_ops_turns_the_fusion_off_within_its_block(monkeypatch):
    layers = nn.Sequential(nn.Conv2d(3, 4, 3, padding=1), nn.ReLU())
    x = torch.randn(1, 3, 8, 8).to(memory_format=torch.channels_last)

    def refuse(*args, **kwargs):
        raise AssertionError("fused call inside plain_ops")

    monkeypatch.setattr(fused, "conv_relu", refuse)
    with torch.no_grad():
        with plain_ops():
            assert not fused._fusable(layers[0], x)
            torch.testing.assert_close(run_layers(layers, x), layers(x))
        with pytest.raises(AssertionError, match="fused call"):
            run_layers(layers, x)


@needs_onednn
def test_plain_ops_holds_for_its_own_thread_only():
    import threading

    conv, x, seen = nn.Conv2d(3, 4, 3, padding=1), torch.randn(1, 3, 8, 8), []

    def other_thread():
        with torch.no_grad():
            seen.append(fused._fusable(conv, x))

    with torch.no_grad(), plain_ops():
        thread = threading.Thread(target=other_thread)
        thread.start()
        thread.join()
        assert not fused._fusable(conv, x)
    assert seen == [True]


def test_run_layers_keeps_autograd_when_gradients_are_on():
    layers = nn.Sequential(nn.Conv2d(3, 4, 3, padding=1), nn.ReLU())
    run_layers(layers, torch.randn(1, 3, 8, 8)).sum().backward()
    assert layers[0].weight.grad is not None


@pytest.mark.parametrize("kind", ["ynet", "ynet_mod"])
def test_predict_is_the_same_with_and_without_fusion(kind):
    model = tiny_model(kind).to(memory_format=torch.channels_last)
    batch = make_batch(model, height=64, width=64)

    def run():
        generator = torch.Generator().manual_seed(1)
        prediction = model.predict(batch["scene"], batch["observed_maps"], num_goals=4, generator=generator)
        return prediction.goal_logits, prediction.trajectories

    fused_run = run()
    with plain_ops():
        torch.testing.assert_close(run(), fused_run, rtol=1e-5, atol=1e-4)


def test_an_adapted_model_predicts_through_the_plain_path_for_its_wrapped_convs():
    model = get_peft_model(tiny_model("ynet"), MoSAConfig(r=1, groups=["encoder"]))
    batch = make_batch(model.base_model.model, height=64, width=64)
    before = batch["observed_maps"].clone()
    prediction = model.predict(batch["scene"], batch["observed_maps"], num_goals=2)
    assert prediction.trajectories.shape == (2, 2, 12, 2) and torch.isfinite(prediction.trajectories).all()
    torch.testing.assert_close(batch["observed_maps"], before, rtol=0, atol=0)


def test_a_forward_hook_is_honoured_without_gradients():
    model = tiny_model("ynet").to(memory_format=torch.channels_last)
    batch = make_batch(model, height=64, width=64)
    seen = []
    model.encoder.stages[1][1].register_forward_hook(lambda module, args, out: seen.append("encoder"))
    model.traj_decoder.center[0].register_forward_hook(lambda module, args, out: seen.append("decoder"))
    features = model.encode(batch["scene"], batch["observed_maps"])
    assert model.traj_decoder.skip_cache(features) is None  # the cached path would bypass the hooked conv
    seen.clear()
    with torch.no_grad():
        model.predict(batch["scene"], batch["observed_maps"], num_goals=2)
    assert seen.count("encoder") == 1 and seen.count("decoder") == 2
