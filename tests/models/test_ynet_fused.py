"""The fused conv + add + ReLU and the fused BCE: the same numbers and gradients as the plain ops, on plain
convolutions and on adapter layers that fold into one, never writing into their input, and off inside ``plain_ops``."""

import pytest
import torch
import torch.nn.functional as F
from peft import get_peft_model
from torch import nn
from ynet_testing import make_batch, tiny_model

from peft_motion import MoSAConfig, ParallelConfig
from peft_motion.models.ynet import fused
from peft_motion.models.ynet.fused import bce_with_logits, conv_relu, plain_ops, run_layers
from peft_motion.precision import native_bf16


needs_onednn = pytest.mark.skipif(not torch.backends.mkldnn.is_available(), reason="this torch build has no oneDNN")
needs_native_bf16 = pytest.mark.skipif(
    not native_bf16("cpu"), reason="the fused bf16 ops run only on a CPU with native bfloat16 (AMX / AVX512-BF16)"
)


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


def test_the_plain_ops_run_where_a_foreign_conv_is_involved():
    conv = nn.Conv2d(3, 4, 3, padding="same")
    x = torch.randn(1, 3, 8, 8)
    with torch.no_grad():
        assert not fused._fusable(conv, x)  # a string padding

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


def _gradients(function, *tensors):
    """``function(*tensors)`` and the gradients of a fixed random projection of it w.r.t. each tensor."""
    leaves = [t.detach().clone().requires_grad_(t.requires_grad) for t in tensors]
    out = function(*leaves)
    projection = torch.randn(out.shape, generator=torch.Generator().manual_seed(3)).to(out.dtype)
    wanted = [leaf for leaf in leaves if leaf.requires_grad]
    return out, torch.autograd.grad((out * projection).sum(), wanted)


@needs_onednn
@pytest.mark.parametrize("channels_last", [False, True])
@pytest.mark.parametrize("with_add", [False, True])
@pytest.mark.parametrize("with_bias", [False, True])
@pytest.mark.parametrize("input_grad", [False, True])
def test_fused_conv_with_gradients_matches_the_plain_ops(channels_last, with_add, with_bias, input_grad):
    torch.manual_seed(0)
    conv = nn.Conv2d(5, 7, 3, padding=1, stride=1, bias=with_bias)
    x, add = torch.randn(2, 5, 12, 10).requires_grad_(input_grad), torch.randn(2, 7, 12, 10).requires_grad_()
    if channels_last:
        conv, x, add = (t.to(memory_format=torch.channels_last) for t in (conv, x, add))
    tensors = (x, conv.weight) + ((conv.bias,) if with_bias else ()) + ((add,) if with_add else ())
    assert fused._fusable(conv, x, with_add=with_add) == (channels_last or not with_add)

    def run(x, weight, *rest):
        bias = rest[0] if with_bias else None
        return conv_relu(conv, x, weight, bias, add=rest[-1] if with_add else None)

    out, grads = _gradients(run, *tensors)
    with plain_ops():
        reference, reference_grads = _gradients(run, *tensors)
    torch.testing.assert_close(out, reference, rtol=1e-5, atol=1e-5)
    assert len(grads) == len(reference_grads) == sum(t.requires_grad for t in tensors)
    for grad, reference_grad in zip(grads, reference_grads):
        torch.testing.assert_close(grad, reference_grad, rtol=1e-5, atol=1e-4)


@needs_onednn
def test_fused_conv_gradients_under_bf16_autocast_reach_the_float32_weight():
    torch.manual_seed(0)
    conv = nn.Conv2d(8, 8, 3, padding=1).to(memory_format=torch.channels_last)
    x = torch.randn(2, 8, 16, 16).to(memory_format=torch.channels_last).requires_grad_()

    def run(x, weight, bias):
        with torch.autocast("cpu", dtype=torch.bfloat16):
            return conv_relu(conv, x, weight, bias)

    out, grads = _gradients(run, x, conv.weight, conv.bias)
    with plain_ops():
        reference, reference_grads = _gradients(run, x, conv.weight, conv.bias)
    assert out.dtype == torch.bfloat16 and [g.dtype for g in grads] == [torch.float32] * 3
    torch.testing.assert_close(out, reference, rtol=0, atol=0)  # the ReLU commutes with bf16 rounding
    for grad, reference_grad in zip(grads, reference_grads):
        torch.testing.assert_close(grad, reference_grad, rtol=0, atol=0)


ADAPTERS = {
    "mosa": MoSAConfig(r=2, target_modules=["0", "2"]),
    "mosa_factorized": MoSAConfig(r=2, target_modules=["0", "2"], conv_layout="factorized"),
    "parallel": ParallelConfig(target_modules=["0", "2"]),
}


class _Stack(nn.Module):
    def __init__(self):
        super().__init__()
        self.layers = nn.Sequential(nn.Conv2d(3, 4, 3, padding=1), nn.ReLU(), nn.Conv2d(4, 4, 3, padding=1), nn.ReLU())

    def forward(self, x):
        return run_layers(self.layers, x)


@needs_onednn
@pytest.mark.parametrize("adapter", list(ADAPTERS))
def test_run_layers_fuses_adapter_layers_that_fold_into_one_conv_with_the_same_gradients(adapter, monkeypatch):
    torch.manual_seed(0)
    model = get_peft_model(_Stack(), ADAPTERS[adapter])
    for name, parameter in model.named_parameters():
        if parameter.requires_grad:  # the adapters start at zero; make them count
            nn.init.normal_(parameter, std=0.1)
    x = torch.randn(2, 3, 8, 8).to(memory_format=torch.channels_last)
    calls = _count_applies(monkeypatch, fused._ConvReLU)

    def loss_and_grads():
        model.zero_grad(set_to_none=True)
        loss = model(x).square().mean()
        loss.backward()
        return loss, [p.grad for p in model.parameters() if p.requires_grad]

    loss, grads = loss_and_grads()
    assert len(calls) == (0 if adapter == "mosa_factorized" else 2)  # a factorised delta is a second conv
    with plain_ops():
        reference, reference_grads = loss_and_grads()
    torch.testing.assert_close(loss, reference, rtol=1e-6, atol=0)
    for grad, reference_grad in zip(grads, reference_grads):
        torch.testing.assert_close(grad, reference_grad, rtol=1e-5, atol=1e-6)


def test_single_conv_declines_where_the_adapter_forward_is_not_one_conv():
    model = get_peft_model(_Stack(), MoSAConfig(r=2, target_modules=["0"], mosa_dropout=0.5))
    layer = model.base_model.model.layers[0]
    model.train()
    assert layer.single_conv() is None  # active dropout: the delta sees another input
    model.eval()
    conv, weight = layer.single_conv()
    assert conv is layer.get_base_layer() and weight is not conv.weight
    with model.disable_adapter():
        assert layer.single_conv()[1] is conv.weight
    model.merge_adapter()
    assert layer.single_conv()[1] is conv.weight


def test_hooks_on_an_adapter_layer_and_on_its_base_conv_are_honoured():
    model = get_peft_model(_Stack(), MoSAConfig(r=2, target_modules=["0"]))
    layer, seen = model.base_model.model.layers[0], []
    layer.register_forward_hook(lambda *args: seen.append("adapter layer"))
    layer.get_base_layer().register_forward_hook(lambda *args: seen.append("base conv"))
    x = torch.randn(1, 3, 8, 8).to(memory_format=torch.channels_last)
    model(x).sum().backward()
    assert seen == ["adapter layer"]  # the folded conv W + dW never calls the base module, fused or not
    seen.clear()
    with model.disable_adapter():
        model(x)
    assert seen == ["base conv", "adapter layer"]


@pytest.mark.parametrize("layout", ["contiguous", "channels_last", "mixed"])
def test_fused_bce_matches_torch_in_value_and_gradient(layout):
    torch.manual_seed(0)
    logits = torch.randn(3, 4, 9, 7) * 6
    targets = torch.rand(3, 4, 9, 7) * (torch.rand(3, 4, 9, 7) > 0.8)
    if layout != "contiguous":
        logits = logits.to(memory_format=torch.channels_last)
    if layout == "channels_last":
        targets = targets.to(memory_format=torch.channels_last)
    logits.requires_grad_()
    loss = bce_with_logits(logits, targets)
    (grad,) = torch.autograd.grad(loss * 1000, logits)
    reference = F.binary_cross_entropy_with_logits(logits, targets)
    (reference_grad,) = torch.autograd.grad(reference * 1000, logits)
    torch.testing.assert_close(loss, reference, rtol=1e-6, atol=1e-7)
    torch.testing.assert_close(grad, reference_grad, rtol=1e-5, atol=1e-7)


def test_fused_bce_checks_its_inputs_and_steps_aside_where_it_must(monkeypatch):
    with pytest.raises(ValueError, match=r"same shape and dtype"):
        bce_with_logits(torch.zeros(2, 3), torch.zeros(2, 4))
    with pytest.raises(ValueError, match=r"same shape and dtype"):
        bce_with_logits(torch.zeros(2, 3), torch.zeros(2, 3, dtype=torch.float64))
    monkeypatch.setattr(
        fused._BCEWithLogitsMean, "apply", lambda *args: pytest.fail("fused BCE where it must not run")
    )
    with plain_ops():
        assert torch.isclose(bce_with_logits(torch.zeros(2, 3), torch.ones(2, 3)), torch.log(torch.tensor(2.0)))
    targets = torch.full((2, 3), 0.25, requires_grad=True)  # soft targets that are trained: torch's BCE
    bce_with_logits(torch.ones(2, 3), targets).backward()
    torch.testing.assert_close(targets.grad, torch.full((2, 3), -1 / 6))


@pytest.mark.parametrize("kind", ["ynet", "ynet_mod"])
def test_a_training_step_is_the_same_with_and_without_fusion(kind):
    model = tiny_model(kind).to(memory_format=torch.channels_last)
    batch = make_batch(model, height=64, width=64)

    def loss_and_grads():
        model.zero_grad(set_to_none=True)
        loss = model(batch["scene"], batch["observed_maps"], batch["future"]).loss
        loss.backward()
        return loss, [p.grad for p in model.parameters()]

    loss, grads = loss_and_grads()
    with plain_ops():
        reference, reference_grads = loss_and_grads()
    torch.testing.assert_close(loss, reference, rtol=1e-6, atol=0)
    for grad, reference_grad in zip(grads, reference_grads):
        torch.testing.assert_close(grad, reference_grad, rtol=1e-4, atol=1e-6)


@pytest.mark.parametrize("kind", ["ynet", "ynet_mod"])
def test_without_native_bf16_a_bf16_step_and_predict_run_the_plain_ops(kind, monkeypatch):
    """On an AVX2-only CPU oneDNN's fused bf16 convolution raises; there every bf16 convolution takes the plain ops
    (the fused BCE and the broadcast concatenation stay: the same numbers as inside ``plain_ops`` to float rounding)."""
    monkeypatch.setattr(fused, "_FUSED_DTYPES", (torch.float32,))
    monkeypatch.setattr(fused, "_SUBPIXEL_MIN_PIXELS", 4)
    calls = [_count_applies(monkeypatch, op) for op in (fused._ConvReLU, fused._ConvCatReLU, fused._SubpixelConv)]
    model = tiny_model(kind).to(memory_format=torch.channels_last)
    batch = make_batch(model, height=64, width=64)

    def step_and_predict():
        model.zero_grad(set_to_none=True)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            loss = model(batch["scene"], batch["observed_maps"], batch["future"]).loss
            loss.backward()
            prediction = model.predict(
                batch["scene"], batch["observed_maps"], num_goals=4, generator=torch.Generator().manual_seed(1)
            )
        return loss, [p.grad for p in model.parameters()], prediction.trajectories

    loss, grads, trajectories = step_and_predict()
    assert calls == [[], [], []]
    with plain_ops():
        reference = step_and_predict()
    torch.testing.assert_close(loss, reference[0], rtol=1e-6, atol=0)
    for grad, reference_grad in zip(grads, reference[1], strict=True):
        torch.testing.assert_close(grad, reference_grad, rtol=1e-4, atol=1e-6)
    torch.testing.assert_close(trajectories, reference[2], rtol=1e-5, atol=1e-4)
    conv, x = nn.Conv2d(3, 4, 3, padding=1), torch.randn(1, 3, 8, 8)
    assert fused._fusable(conv, x) == torch.backends.mkldnn.is_available()  # fp32 still fuses
    with torch.autocast("cpu", dtype=torch.bfloat16):
        assert not fused._fusable(conv, x)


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


@needs_onednn
def test_double_backward_needs_plain_ops():
    conv = nn.Conv2d(3, 4, 3, padding=1)
    x = torch.randn(1, 3, 8, 8, requires_grad=True)

    def gradient_penalty():
        (grad,) = torch.autograd.grad(conv_relu(conv, x).square().sum(), x, create_graph=True)
        grad.square().sum().backward()

    with pytest.raises(RuntimeError, match="once_differentiable|double backward|twice"):
        gradient_penalty()
    with plain_ops():
        gradient_penalty()
    assert conv.weight.grad is not None


def _count_applies(monkeypatch, function: type[torch.autograd.Function]) -> list:
    """A list that grows by one at each ``function.apply`` call (which still runs)."""
    calls = []
    monkeypatch.setattr(function, "apply", lambda *a, _apply=function.apply: calls.append(1) or _apply(*a))
    return calls


def _with_gradients(out, tensors, layout=torch.contiguous_format):
    """``out`` and the gradients of a fixed random projection of it (stored in ``layout``) w.r.t. ``tensors``."""
    projection = torch.randn(out.shape, generator=torch.Generator().manual_seed(3)).to(out.dtype)
    projection = projection.contiguous(memory_format=layout)
    return out, torch.autograd.grad((out * projection).sum(), tensors)


@needs_onednn
@pytest.mark.parametrize("widths", [(3, 4), (3, 4, 1), (1, 6, 2)])
@pytest.mark.parametrize("with_bias", [False, True])
def test_conv_cat_relu_matches_the_conv_of_the_concatenation_in_value_and_gradients(widths, with_bias, monkeypatch):
    torch.manual_seed(0)
    conv = nn.Conv2d(sum(widths), 5, 3, padding=1, bias=with_bias).to(memory_format=torch.channels_last)
    parts = [torch.randn(2, w, 12, 10).to(memory_format=torch.channels_last).requires_grad_() for w in widths]
    tensors = [conv.weight, *([conv.bias] if with_bias else []), *parts]
    calls = _count_applies(monkeypatch, fused._ConvCatReLU)
    out, grads = _with_gradients(fused.conv_cat_relu(conv, parts), tensors)
    assert calls == [1]
    reference, reference_grads = _with_gradients(F.relu(conv(torch.cat(parts, dim=1))), tensors)
    torch.testing.assert_close(out, reference, rtol=1e-5, atol=1e-5)
    for grad, reference_grad in zip(grads, reference_grads, strict=True):
        torch.testing.assert_close(grad, reference_grad, rtol=1e-5, atol=1e-4)


@needs_onednn
def test_conv_cat_relu_under_bf16_autocast_gives_float32_gradients_within_bf16_rounding():
    torch.manual_seed(0)
    conv = nn.Conv2d(12, 8, 3, padding=1).to(memory_format=torch.channels_last)
    parts = [torch.randn(2, w, 16, 16).to(memory_format=torch.channels_last).requires_grad_() for w in (8, 4)]
    tensors = [conv.weight, conv.bias, *parts]
    with torch.autocast("cpu", dtype=torch.bfloat16):
        out, grads = _with_gradients(fused.conv_cat_relu(conv, parts), tensors)
        with plain_ops():
            reference, reference_grads = _with_gradients(fused.conv_cat_relu(conv, parts), tensors)
    assert out.dtype == torch.bfloat16 and [g.dtype for g in grads] == [torch.float32] * 4
    torch.testing.assert_close(out.float(), reference.float(), rtol=2e-2, atol=5e-2)  # partial sums round to bf16
    # A near-zero output may round to the other side of its ReLU: one such pixel moves a weight gradient by ~3 %.
    for grad, reference_grad in zip(grads, reference_grads, strict=True):
        assert (grad - reference_grad).norm() < 6e-2 * reference_grad.norm()


def _stack_with_mosa():
    """``_Stack`` with MoSA (r = 2, non-zero adapters) on its first conv: the model, that layer, the adapters."""
    torch.manual_seed(0)
    model = get_peft_model(_Stack(), MoSAConfig(r=2, target_modules=["0"]))
    adapters = [p for p in model.parameters() if p.requires_grad]
    for parameter in adapters:
        nn.init.normal_(parameter, std=0.1)
    return model, model.base_model.model.layers[0], adapters


@needs_onednn
def test_conv_cat_relu_folds_a_mosa_layer_and_steps_aside_for_nchw_parts_and_hooks(monkeypatch):
    _, layer, adapters = _stack_with_mosa()
    parts = [torch.randn(2, w, 8, 8).to(memory_format=torch.channels_last) for w in (2, 1)]
    calls = _count_applies(monkeypatch, fused._ConvCatReLU)
    out, grads = _with_gradients(fused.conv_cat_relu(layer, parts), adapters)
    assert calls == [1]
    with plain_ops():
        reference, reference_grads = _with_gradients(fused.conv_cat_relu(layer, parts), adapters)
    torch.testing.assert_close(out, reference, rtol=1e-5, atol=1e-6)
    for grad, reference_grad in zip(grads, reference_grads, strict=True):
        torch.testing.assert_close(grad, reference_grad, rtol=1e-5, atol=1e-6)
    assert calls == [1]  # not inside plain_ops
    relu_calls = _count_applies(monkeypatch, fused._ConvReLU)
    fused.conv_cat_relu(layer, [p.contiguous() for p in parts])  # NCHW parts: the concatenation, conv + ReLU fused
    assert relu_calls == [1]
    seen = []
    layer.register_forward_hook(lambda *args: seen.append("hook"))
    fused.conv_cat_relu(layer, parts)  # a hook: the layer is called on the concatenation
    assert calls == [1] and seen == ["hook"]


@needs_onednn
@pytest.mark.parametrize("kind", ["ynet", "ynet_mod"])
def test_a_channels_last_training_forward_runs_every_decoder_level_without_its_concatenation(kind, monkeypatch):
    model = tiny_model(kind)
    batch = make_batch(model, height=64, width=64)
    calls = _count_applies(monkeypatch, fused._ConvCatReLU)
    model(batch["scene"], batch["observed_maps"], batch["future"])
    assert calls == []  # NCHW
    model.to(memory_format=torch.channels_last)
    with torch.no_grad():
        model(batch["scene"], batch["observed_maps"], batch["future"])
    assert calls == []  # no gradients: the measured inference path
    model(batch["scene"], batch["observed_maps"], batch["future"])
    assert len(calls) == len(model.goal_decoder.decoder) + len(model.traj_decoder.decoder)


@pytest.mark.parametrize("layout", [torch.contiguous_format, torch.channels_last])
@pytest.mark.parametrize("batch_one", ["first", "second", "none"])
@pytest.mark.parametrize("dtype", [torch.float32, torch.bfloat16])
def test_broadcast_cat_matches_the_cat_of_the_expanded_parts_in_value_and_gradients(layout, batch_one, dtype):
    generator = torch.Generator().manual_seed(0)
    batches = {"first": (1, 5), "second": (5, 1), "none": (5, 5)}[batch_one]
    parts = [
        torch.randn(b, c, 6, 7, generator=generator).to(dtype).to(memory_format=layout).requires_grad_()
        for b, c in zip(batches, (3, 4))
    ]
    out, grads = _with_gradients(fused.broadcast_cat(parts, layout), parts, layout)  # gradients arrive in layout
    expanded = torch.cat([part.expand(5, -1, -1, -1) for part in parts], dim=1)
    reference, reference_grads = _with_gradients(expanded, parts, layout)
    assert out.is_contiguous(memory_format=layout) and out.dtype == dtype
    torch.testing.assert_close(out, reference, rtol=0, atol=0)
    for part, grad, reference_grad in zip(parts, grads, reference_grads):
        assert grad.shape == part.shape and grad.is_contiguous(memory_format=layout)
        torch.testing.assert_close(grad, reference_grad)  # batch sums in another order: within rounding


def test_broadcast_cat_promotes_dtypes_as_cat_does_and_is_plain_inside_plain_ops(monkeypatch):
    scene, motion = torch.randn(1, 2, 4, 4, dtype=torch.bfloat16), torch.randn(3, 2, 4, 4)
    out = fused.broadcast_cat([scene, motion], torch.channels_last)
    assert out.dtype == torch.float32 and out.shape == (3, 4, 4, 4)
    torch.testing.assert_close(out[:, :2], scene.float().expand(3, -1, -1, -1), rtol=0, atol=0)
    calls = []
    monkeypatch.setattr(fused._BroadcastCat, "apply", lambda *a: calls.append(1))
    with plain_ops():
        plain = fused.broadcast_cat([scene.float(), motion], torch.channels_last)
    assert calls == [] and plain.is_contiguous(memory_format=torch.channels_last)
    torch.testing.assert_close(plain, out, rtol=0, atol=0)
    fused.broadcast_cat([scene, motion], torch.channels_last)
    assert calls == [1]


def test_compute_dtype_is_what_autocast_casts_a_convolution_input_to():
    x32, x64, x16 = torch.ones(1), torch.ones(1, dtype=torch.float64), torch.ones(1, dtype=torch.bfloat16)
    assert [fused.compute_dtype(x) for x in (x32, x64, x16)] == [torch.float32, torch.float64, torch.bfloat16]
    with torch.autocast("cpu", dtype=torch.bfloat16):
        assert [fused.compute_dtype(x) for x in (x32, x64, x16)] == [torch.bfloat16, torch.float64, torch.bfloat16]
        conv = torch.nn.Conv2d(1, 1, 1)
        assert conv(torch.ones(1, 1, 2, 2)).dtype == fused.compute_dtype(x32)  # autocast's own choice


def test_broadcast_cat_builds_its_output_on_the_parts_device():
    parts = [torch.empty(1, 2, 4, 4, device="meta"), torch.empty(3, 5, 4, 4, device="meta", requires_grad=True)]
    out = fused.broadcast_cat(parts, torch.channels_last)
    assert out.device.type == "meta" and out.shape == (3, 7, 4, 4)
    (grad,) = torch.autograd.grad(out.sum(), parts[1])
    assert grad.device.type == "meta" and grad.shape == (3, 5, 4, 4)


def _interpolate_then(layer, x):
    return layer(F.interpolate(x, scale_factor=2, mode="bilinear", align_corners=False))


@pytest.mark.parametrize("size", [(2, 2), (2, 5), (3, 3), (9, 7)])
@pytest.mark.parametrize("layout", [torch.contiguous_format, torch.channels_last])
@pytest.mark.parametrize("with_bias", [False, True])
def test_subpixel_upsample_conv_is_interpolate_then_conv_in_value_and_gradients(size, layout, with_bias):
    torch.manual_seed(0)
    conv = nn.Conv2d(4, 3, 3, padding=1, bias=with_bias).double()
    x = torch.randn(2, 4, *size, dtype=torch.float64).to(memory_format=layout).requires_grad_()
    tensors = [x, conv.weight, *([conv.bias] if with_bias else [])]
    out, grads = _with_gradients(fused.subpixel_upsample_conv(conv, conv.weight, x), tensors, layout)
    reference, reference_grads = _with_gradients(_interpolate_then(conv, x), tensors, layout)
    assert out.is_contiguous(memory_format=layout)
    torch.testing.assert_close(out, reference, rtol=1e-12, atol=1e-12)
    for grad, reference_grad in zip(grads, reference_grads, strict=True):
        torch.testing.assert_close(grad, reference_grad, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("trained", ["input", "weight", "bias"])
def test_subpixel_upsample_conv_gives_gradients_only_where_asked(trained):
    torch.manual_seed(0)
    conv = nn.Conv2d(4, 3, 3, padding=1).double().requires_grad_(False)
    x = torch.randn(2, 4, 5, 6, dtype=torch.float64)
    tensor = {"input": x, "weight": conv.weight, "bias": conv.bias}[trained].requires_grad_()
    grad = _with_gradients(fused.subpixel_upsample_conv(conv, conv.weight, x), [tensor])[1][0]
    reference = _with_gradients(_interpolate_then(conv, x), [tensor])[1][0]
    torch.testing.assert_close(grad, reference, rtol=1e-12, atol=1e-12)


def test_subpixel_upsample_conv_refuses_what_it_cannot_compute():
    conv = nn.Conv2d(4, 3, 3, padding=1)
    with pytest.raises(ValueError, match=r"at least 2x2 \(got \(1, 5\)\)"):
        fused.subpixel_upsample_conv(conv, conv.weight, torch.randn(1, 4, 1, 5))
    wide = nn.Conv2d(4, 3, 5, padding=2)
    with pytest.raises(ValueError, match=r"3x3 conv with stride 1 and zero padding 1 \(got kernel \(5, 5\)"):
        fused.subpixel_upsample_conv(wide, wide.weight, torch.randn(1, 4, 4, 4))
    reflecting = nn.Conv2d(4, 3, 3, padding=1, padding_mode="reflect")
    with pytest.raises(ValueError, match=r"padding \(1, 1\) 'reflect'"):
        fused.subpixel_upsample_conv(reflecting, reflecting.weight, torch.randn(1, 4, 4, 4))


def test_subpixel_upsample_conv_under_bf16_autocast_gives_float32_gradients_within_bf16_rounding():
    torch.manual_seed(0)
    conv = nn.Conv2d(16, 8, 3, padding=1)
    x = torch.randn(2, 16, 12, 10).to(memory_format=torch.channels_last).requires_grad_()
    tensors = [x, conv.weight, conv.bias]
    with torch.autocast("cpu", dtype=torch.bfloat16):
        out, grads = _with_gradients(fused.subpixel_upsample_conv(conv, conv.weight, x), tensors)
        reference, reference_grads = _with_gradients(_interpolate_then(conv, x), tensors)
    assert out.dtype == torch.bfloat16 and [g.dtype for g in grads] == [torch.float32] * 3
    torch.testing.assert_close(out.float(), reference.float(), rtol=2e-2, atol=2e-2)
    for grad, reference_grad in zip(grads, reference_grads, strict=True):
        assert (grad - reference_grad).norm() < 2e-2 * reference_grad.norm()


@needs_onednn
@needs_native_bf16
def test_upsample_conv_goes_sub_pixel_in_bf16_from_the_size_threshold_up_only(monkeypatch):
    torch.manual_seed(0)
    conv = nn.Conv2d(8, 4, 3, padding=1)
    calls = _count_applies(monkeypatch, fused._SubpixelConv)
    monkeypatch.setattr(fused, "_SUBPIXEL_MIN_PIXELS", 6 * 6)
    large, small = torch.randn(2, 8, 6, 6), torch.randn(2, 8, 5, 6)
    fp32 = fused.upsample_conv(conv, large)
    assert calls == []  # fp32 keeps the plain ops, to the bit
    torch.testing.assert_close(fp32, _interpolate_then(conv, large), rtol=0, atol=0)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        fused.upsample_conv(conv, small)
        assert calls == []
        out = fused.upsample_conv(conv, large)
        assert calls == [1]
        with plain_ops():
            reference = fused.upsample_conv(conv, large)
        assert calls == [1]
        seen = []
        handle = conv.register_forward_hook(lambda *args: seen.append("hook"))
        fused.upsample_conv(conv, large)
        assert calls == [1] and seen == ["hook"]
        handle.remove()
    torch.testing.assert_close(out.float(), reference.float(), rtol=2e-2, atol=2e-2)


@needs_onednn
def test_upsample_conv_folds_a_mosa_layer_with_the_same_adapter_gradients(monkeypatch):
    model, layer, adapters = _stack_with_mosa()
    x = torch.randn(2, 3, 6, 7, dtype=torch.float64)
    model.double()
    calls = _count_applies(monkeypatch, fused._SubpixelConv)
    conv, weight = fused._single_conv(layer)
    out, grads = _with_gradients(fused.subpixel_upsample_conv(conv, weight, x), adapters)
    assert calls == [1]
    reference, reference_grads = _with_gradients(_interpolate_then(layer, x), adapters)
    torch.testing.assert_close(out, reference, rtol=1e-12, atol=1e-12)
    for grad, reference_grad in zip(grads, reference_grads, strict=True):
        torch.testing.assert_close(grad, reference_grad, rtol=1e-10, atol=1e-12)


@needs_onednn
@needs_native_bf16
@pytest.mark.parametrize("kind", ["ynet", "ynet_mod"])
def test_a_bf16_training_step_with_sub_pixel_decoder_levels_is_within_bf16_rounding_of_the_plain_one(
    kind, monkeypatch
):
    model = tiny_model(kind).to(memory_format=torch.channels_last)
    batch = make_batch(model, height=64, width=64)
    calls = _count_applies(monkeypatch, fused._SubpixelConv)
    monkeypatch.setattr(fused, "_SUBPIXEL_MIN_PIXELS", 4)

    def loss_and_grads():
        model.zero_grad(set_to_none=True)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            loss = model(batch["scene"], batch["observed_maps"], batch["future"]).loss
        loss.backward()
        return loss, [p.grad for p in model.parameters()]

    loss, grads = loss_and_grads()
    levels = len(model.goal_decoder.upsample_conv) + len(model.traj_decoder.upsample_conv)
    assert len(calls) == levels
    with plain_ops():
        reference, reference_grads = loss_and_grads()
    assert len(calls) == levels
    torch.testing.assert_close(loss, reference, rtol=1e-2, atol=0)
    total = torch.cat([(g - r).flatten() for g, r in zip(grads, reference_grads)]).norm()
    assert total < 5e-2 * torch.cat([r.flatten() for r in reference_grads]).norm()
