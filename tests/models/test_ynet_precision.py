"""bf16 autocast: convolutions in bfloat16, loss / sampling in float32, results close to float32."""

import warnings

import pytest
import torch
from ynet_testing import make_batch, tiny_model

from peft_motion import precision
from peft_motion.precision import autocast, check_precision, native_bf16, resolve_precision, run_precision


@pytest.mark.parametrize("kind", ["ynet", "ynet_mod"])
def test_bf16_loss_is_float32_and_close_to_fp32(kind):
    model = tiny_model(kind).train()
    batch = make_batch(model)
    inputs = {key: batch[key] for key in ("scene", "observed_maps", "future")}
    reference = model(**inputs)
    with autocast("bf16"):
        mixed = model(**inputs)
    assert mixed.loss.dtype == torch.float32 and mixed.goal_logits.dtype == torch.float32
    assert mixed.loss.item() == pytest.approx(reference.loss.item(), rel=2e-2)
    assert not torch.equal(mixed.goal_logits, reference.goal_logits)  # the convs did run in bfloat16
    mixed.loss.backward()
    grads = [p.grad for p in model.parameters()]
    assert all(g is not None and g.dtype == torch.float32 and torch.isfinite(g).all() for g in grads)


def test_bf16_convolutions_run_in_bfloat16():
    model = tiny_model("ynet")
    batch = make_batch(model)
    seen = []
    model.encoder.stages[0][0].register_forward_hook(lambda module, args, out: seen.append(out.dtype))
    with autocast("bf16"):
        model(batch["scene"], batch["observed_maps"])
    model(batch["scene"], batch["observed_maps"])
    assert seen == [torch.bfloat16, torch.float32]


@pytest.mark.parametrize("kind", ["ynet", "ynet_mod"])
def test_predict_in_bf16_returns_float32_forecasts_near_fp32(kind):
    model = tiny_model(kind)
    batch = make_batch(model, height=64, width=64)
    args = (batch["scene"], batch["observed_maps"])

    def run(precision):
        generator = torch.Generator().manual_seed(3)
        return model.predict(*args, observed=batch["observed"], num_goals=4, generator=generator, precision=precision)

    reference, mixed = run(None), run("bf16")
    assert mixed.trajectories.dtype == torch.float32 and mixed.goal_logits.dtype == torch.float32
    assert mixed.trajectories.shape == reference.trajectories.shape
    assert torch.allclose(mixed.goal_logits, reference.goal_logits, atol=0.1, rtol=0.05)


def test_precision_values_are_checked_and_auto_resolves():
    assert check_precision("bf16") == "bf16"
    with pytest.raises(ValueError, match="precision: expected one of"):
        check_precision("fp16")
    assert resolve_precision("auto") == ("bf16" if native_bf16("cpu") else "fp32")
    assert resolve_precision("fp32") == "fp32"
    assert isinstance(autocast("fp32"), type(autocast(None)))


@pytest.mark.parametrize("kind", ["ynet", "ynet_mod"])
@pytest.mark.parametrize("layout", [torch.contiguous_format, torch.channels_last])
def test_encoder_inputs_are_cast_once_to_what_autocast_gives_the_first_convs(kind, layout):
    model = tiny_model(kind).to(memory_format=layout)
    batch = make_batch(model)
    scene, maps = batch["scene"][:1], batch["observed_maps"]
    seen = []
    first_convs = [model.encoder.stages[0][0]] if kind == "ynet" else [
        model.encoder.scene_stages[0][0], model.encoder.motion_stages[0][0]
    ]  # fmt: skip
    for conv in first_convs:
        conv.register_forward_pre_hook(lambda module, args: seen.append(args[0]))
    with autocast("bf16"):
        features = model.encode(scene, maps)
    # the authors' order: the inputs (concatenated for Y-Net) in the layout, in float32; autocast casts in the conv
    if kind == "ynet":
        expected_inputs = [torch.cat([scene.expand(len(maps), -1, -1, -1), maps], dim=1)]
    else:
        expected_inputs = [scene, maps]
    assert len(seen) == len(expected_inputs)
    for got, expected in zip(seen, expected_inputs):
        assert got.dtype == torch.bfloat16 and got.is_contiguous(memory_format=layout)
        assert torch.equal(got, expected.to(torch.bfloat16))
    with torch.autocast("cpu", dtype=torch.bfloat16), torch.no_grad():
        fp32_inputs = [x.contiguous(memory_format=layout) for x in expected_inputs]
        reference = model.encoder(*fp32_inputs)
    assert all(torch.equal(f, r) for f, r in zip(features, reference))  # bit for bit
    assert model.encode(scene, maps)[0].dtype == torch.float32  # no autocast: no cast


def test_explicit_bf16_without_native_support_warns_and_auto_resolves_to_fp32(monkeypatch):
    monkeypatch.setattr(precision, "native_bf16", lambda device_type="cpu": False)
    precision._warn_emulated_bf16.cache_clear()  # it warns once per process: earlier tests may have used it
    with pytest.warns(UserWarning, match="no native bfloat16.*emulated"):
        assert resolve_precision("bf16") == "bf16"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert resolve_precision("bf16") == "bf16"  # not again: autocast resolves at every forward
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert resolve_precision("auto") == "fp32" and run_precision("auto") == "fp32"
    monkeypatch.setattr(precision, "native_bf16", lambda device_type="cpu": True)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert resolve_precision("bf16") == "bf16" and run_precision("auto") == "bf16"
