"""predict's goal-independent cache: the features' share of each trajectory-decoder level's first conv is computed
once for all K waypoint sets, with the same logits as the plain decoder; an adapted first conv falls back."""

import pytest
import torch
from peft import get_peft_model
from ynet_testing import make_batch, tiny_model

from peft_motion import MoSAConfig


@pytest.mark.parametrize("kind", ["ynet", "ynet_mod"])
@pytest.mark.parametrize("preset", ["sdd_shortterm", "sdd_longterm"])
@pytest.mark.parametrize("channels_last", [False, True])
def test_cached_decoding_equals_the_plain_decoder(kind, preset, channels_last):
    model = tiny_model(kind, preset)
    if channels_last:
        model.to(memory_format=torch.channels_last)
    batch = make_batch(model, height=64, width=96)
    with torch.no_grad():
        features = model.encode(batch["scene"], batch["observed_maps"])
        waypoints = batch["future"][:, model.config.waypoints]
        cache = model.traj_decoder.skip_cache(features)
        assert cache is not None and len(cache) == len(features)
        torch.testing.assert_close(
            model.decode_trajectories(features, waypoints, cache),
            model.decode_trajectories(features, waypoints),
            rtol=1e-5,
            atol=1e-5,
        )


def test_predict_gives_the_same_forecasts_with_and_without_the_cache(monkeypatch):
    model = tiny_model("ynet")
    batch = make_batch(model, height=64, width=64)

    def run():
        generator = torch.Generator().manual_seed(1)
        return model.predict(batch["scene"], batch["observed_maps"], num_goals=4, generator=generator).trajectories

    cached = run()
    monkeypatch.setattr(type(model.traj_decoder), "skip_cache", lambda self, features: None)
    torch.testing.assert_close(run(), cached, rtol=1e-5, atol=1e-4)


def test_an_adapted_first_conv_is_decoded_without_the_cache():
    model = get_peft_model(tiny_model("ynet"), MoSAConfig(r=1, target_modules=["traj_decoder.center.0"]))
    base = model.base_model.model
    batch = make_batch(base, height=64, width=64)
    features = base.encode(batch["scene"], batch["observed_maps"])
    assert base.traj_decoder.skip_cache(features) is None
    assert model.predict(batch["scene"], batch["observed_maps"], num_goals=2).trajectories.shape == (2, 2, 12, 2)


@pytest.mark.parametrize("with_trajectories", [True, False])
def test_predict_rounds_equal_one_predict_per_generator_and_encode_once(monkeypatch, with_trajectories):
    model = tiny_model("ynet")
    batch = make_batch(model, height=64, width=64)
    seeds = [3, 4, 5]
    singles = [
        model.predict(
            batch["scene"],
            batch["observed_maps"],
            num_goals=4,
            generator=torch.Generator().manual_seed(seed),
            with_trajectories=with_trajectories,
        )
        for seed in seeds
    ]
    encodes = []
    original = type(model).encode
    monkeypatch.setattr(type(model), "encode", lambda self, *a: encodes.append(1) or original(self, *a))
    rounds = model.predict_rounds(
        batch["scene"],
        batch["observed_maps"],
        [torch.Generator().manual_seed(seed) for seed in seeds],
        num_goals=4,
        with_trajectories=with_trajectories,
    )
    assert len(encodes) == 1 and len(rounds) == 3
    assert not torch.equal(rounds[0].goals, rounds[1].goals)  # the rounds draw differently
    for single, round_ in zip(singles, rounds):
        torch.testing.assert_close(round_.goals, single.goals, rtol=0, atol=0)
        if with_trajectories:
            torch.testing.assert_close(round_.trajectories, single.trajectories, rtol=0, atol=0)
        else:
            assert round_.trajectories is None


def test_predict_rounds_refuses_an_empty_list_of_rounds():
    model = tiny_model("ynet")
    batch = make_batch(model, height=64, width=64)
    with pytest.raises(ValueError, match="at least one round"):
        model.predict_rounds(batch["scene"], batch["observed_maps"], [])
