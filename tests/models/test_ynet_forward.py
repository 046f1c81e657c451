"""Y-Net forward (loss, teacher forcing), predict and the bad-input errors."""

import pytest
import torch
import torch.nn.functional as F
from ynet_testing import make_batch, tiny_model

from peft_motion.models.ynet.heatmaps import crop_heatmaps, distance_template, gaussian_template
from peft_motion.models.ynet.modeling_ynet import waypoint_pyramid


def test_forward_without_future_returns_goal_logits_only(kind):
    model = tiny_model(kind)
    batch = make_batch(model)
    out = model(batch["scene"], batch["observed_maps"])
    assert out.loss is None and out.traj_logits is None
    assert out.goal_logits.shape == (2, 12, 64, 96)


def test_loss_is_scaled_bce_of_both_decoders_against_gaussian_targets(kind):
    model = tiny_model(kind, "sdd_longterm")
    batch = make_batch(model)
    out = model(batch["scene"], batch["observed_maps"], batch["future"])
    cfg = model.config
    targets = crop_heatmaps(gaussian_template(cfg.heatmap_template_size, 31, 4.0), batch["future"], 64, 96)
    features = model.encode(batch["scene"], batch["observed_maps"])
    waypoint_maps = crop_heatmaps(distance_template(cfg.heatmap_template_size), batch["future"][:, [14, 29]], 64, 96)
    traj_input = [
        torch.cat([f, F.avg_pool2d(waypoint_maps, 2**i) if i else waypoint_maps], dim=1)
        for i, f in enumerate(features)
    ]
    traj_logits = model.traj_decoder(traj_input)
    expected = 1000 * (
        F.binary_cross_entropy_with_logits(out.goal_logits, targets)
        + F.binary_cross_entropy_with_logits(traj_logits, targets)
    )
    assert torch.allclose(out.traj_logits, traj_logits)
    assert torch.allclose(out.loss, expected)


@pytest.mark.parametrize("channels_last", [False, True])
def test_decoder_extras_equal_concatenated_skip_features_with_their_gradients(kind, channels_last):
    model = tiny_model(kind)
    if channels_last:
        model.to(memory_format=torch.channels_last)
    batch = make_batch(model)
    features = [f.detach().requires_grad_() for f in model.encode(batch["scene"], batch["observed_maps"])]
    n_maps = len(model.config.waypoints)
    extras = [torch.rand(f.shape[0], n_maps, *f.shape[2:]).requires_grad_() for f in features]

    def run(use_extras: bool):
        model.zero_grad()
        if use_extras:
            logits = model.traj_decoder(features, extras)
        else:
            logits = model.traj_decoder([torch.cat([f, e], dim=1) for f, e in zip(features, extras)])
        logits.square().mean().backward()
        grads = [t.grad.clone() for t in (*features, *extras)] + [
            p.grad.clone() for p in model.traj_decoder.parameters()
        ]
        for t in (*features, *extras):
            t.grad = None
        return logits, grads

    (logits, grads), (reference, reference_grads) = run(True), run(False)
    torch.testing.assert_close(logits, reference, rtol=1e-5, atol=1e-6)  # channels_last: one conv per part
    for grad, reference_grad in zip(grads, reference_grads):
        torch.testing.assert_close(grad, reference_grad, rtol=1e-5, atol=1e-6)


def test_loss_decreases_on_a_tiny_overfit(kind):
    model = tiny_model(kind, seed=1).train()
    batch = make_batch(model, batch=2, height=32, width=32, seed=1)
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-2)
    losses = []
    for _ in range(30):
        loss = model(batch["scene"], batch["observed_maps"], batch["future"]).loss
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        losses.append(loss.item())
    assert losses[-1] < 0.5 * losses[0]


def test_scene_of_batch_one_is_shared_by_all_agents(kind):
    model = tiny_model(kind)
    batch = make_batch(model, batch=3)
    shared = batch["scene"][:1]
    out_shared = model(shared, batch["observed_maps"]).goal_logits
    out_expanded = model(shared.expand(3, -1, -1, -1), batch["observed_maps"]).goal_logits
    assert torch.allclose(out_shared, out_expanded, atol=1e-6)


@pytest.mark.parametrize(
    "preset, overrides, k, n_waypoints",
    [
        ("sdd_shortterm", {}, 4, 1),
        ("sdd_shortterm", {"use_ttst": True, "ttst_num_samples": 200}, 4, 1),
        ("ind_longterm", {}, 4, 2),
        ("ind_longterm", {"num_trajectories": 2}, 8, 2),
        ("ind_longterm", {"use_cws": True, "num_trajectories": 2}, 8, 2),
        ("ind_longterm", {"use_ttst": True, "use_cws": True, "ttst_num_samples": 200}, 4, 2),
    ],
)
def test_predict_shapes_and_seeded_determinism(kind, preset, overrides, k, n_waypoints):
    model = tiny_model(kind, preset, num_goals=4, **overrides)
    batch = make_batch(model, height=32, width=64)
    runs = [
        model.predict(
            batch["scene"], batch["observed_maps"], batch["observed"], generator=torch.Generator().manual_seed(seed)
        )
        for seed in (7, 7, 8)
    ]
    pred = runs[0]
    cfg = model.config
    assert pred.trajectories.shape == (2, k, cfg.pred_len, 2)
    assert pred.goals.shape == (2, k, 2)
    assert pred.waypoints.shape == (2, k, n_waypoints, 2)
    assert torch.equal(pred.goals, pred.waypoints[:, :, -1])
    assert pred.goal_logits.shape == (2, cfg.pred_len, 32, 64)
    assert torch.isfinite(pred.trajectories).all()
    assert torch.equal(runs[0].trajectories, runs[1].trajectories)
    assert not torch.equal(runs[0].waypoints, runs[2].waypoints)
    x, y = pred.waypoints[..., 0], pred.waypoints[..., 1]
    assert ((x >= 0) & (x <= 63) & (y >= 0) & (y <= 31)).all()


def test_predict_without_trajectories_draws_the_same_goals_and_decodes_nothing(kind):
    model = tiny_model(kind, num_goals=4)
    batch = make_batch(model, height=32, width=32)
    goals_only, full = (
        model.predict(
            batch["scene"],
            batch["observed_maps"],
            batch["observed"],
            generator=torch.Generator().manual_seed(3),
            with_trajectories=decode,
        )
        for decode in (False, True)
    )
    assert goals_only.trajectories is None
    assert torch.equal(goals_only.goals, full.goals) and torch.equal(goals_only.goal_logits, full.goal_logits)


def test_predict_defaults_to_config_num_goals(kind):
    model = tiny_model(kind, num_goals=3)
    batch = make_batch(model, batch=1, height=32, width=32)
    assert model.predict(batch["scene"], batch["observed_maps"]).goals.shape == (1, 3, 2)


def test_predict_samples_distinct_goals_without_replacement(kind):
    model = tiny_model(kind)
    batch = make_batch(model, height=32, width=32)
    goals = model.predict(
        batch["scene"], batch["observed_maps"], num_goals=12, generator=torch.Generator().manual_seed(0)
    ).goals
    assert goals.shape == (2, 12, 2)
    for agent in goals:
        assert len({tuple(g.tolist()) for g in agent}) == 12
    assert torch.equal(goals, goals.round())


def test_predict_trajectory_is_the_softargmax_of_the_decoder_conditioned_on_the_sampled_goal():
    model = tiny_model("ynet")
    batch = make_batch(model, batch=1, height=32, width=32)
    pred = model.predict(
        batch["scene"], batch["observed_maps"], num_goals=2, generator=torch.Generator().manual_seed(0)
    )
    features = model.encode(batch["scene"], batch["observed_maps"])
    logits = model.decode_trajectories(features, pred.waypoints[:, 1])
    probabilities = torch.softmax(logits.flatten(-2), -1).view_as(logits)
    ys, xs = torch.meshgrid(torch.arange(32.0), torch.arange(32.0), indexing="ij")
    expected = torch.stack([(probabilities * xs).sum((-2, -1)), (probabilities * ys).sum((-2, -1))], -1)
    assert torch.allclose(pred.trajectories[:, 1], expected, atol=1e-3)


# ---- bad input -----------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "field, mutate, message",
    [
        ("scene", lambda t: t[:, :5], r"scene has 5 channels, expected semantic_classes=6"),
        ("observed_maps", lambda t: t[:, :7], r"observed_maps has 7 channels, expected obs_len=8"),
        ("scene", lambda t: t[0], r"scene must be \(B, C, H, W\)"),
    ],
)
def test_wrong_channel_counts_and_ranks_are_rejected(kind, field, mutate, message):
    model = tiny_model(kind)
    batch = make_batch(model)
    batch[field] = mutate(batch[field])
    with pytest.raises(ValueError, match=message):
        model(batch["scene"], batch["observed_maps"])


def test_spatial_size_not_a_multiple_of_32_is_rejected(kind):
    model = tiny_model(kind)
    batch = make_batch(model, height=48, width=64)
    with pytest.raises(ValueError, match="multiples of 32, got 48x64"):
        model(batch["scene"], batch["observed_maps"])
    with pytest.raises(ValueError, match="multiples of 32"):
        model.predict(batch["scene"], batch["observed_maps"])


def test_mismatched_scene_and_map_sizes_or_batches_are_rejected(kind):
    model = tiny_model(kind)
    batch = make_batch(model, batch=3)
    with pytest.raises(ValueError, match="observed_maps are"):
        model(batch["scene"], batch["observed_maps"][..., :32])
    with pytest.raises(ValueError, match="scene batch 2 must be 1 or match observed_maps batch 3"):
        model(batch["scene"][:2], batch["observed_maps"])


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_non_finite_coordinates_are_rejected(kind, bad):
    model = tiny_model(kind, "ind_longterm", use_cws=True)
    batch = make_batch(model)
    future, observed = batch["future"].clone(), batch["observed"].clone()
    future[0, 3, 1] = bad
    observed[1, 0, 0] = bad
    with pytest.raises(ValueError, match="future contains NaN or inf"):
        model(batch["scene"], batch["observed_maps"], future)
    with pytest.raises(ValueError, match="observed contains NaN or inf"):
        model.predict(batch["scene"], batch["observed_maps"], observed)


def test_future_of_the_wrong_length_is_rejected(kind):
    model = tiny_model(kind)
    batch = make_batch(model)
    with pytest.raises(ValueError, match=r"future must have shape \(2, 12, 2\), got \(2, 11, 2\)"):
        model(batch["scene"], batch["observed_maps"], batch["future"][:, :11])


def test_cws_without_observed_positions_is_rejected(kind):
    model = tiny_model(kind, "ind_longterm", use_cws=True)
    batch = make_batch(model)
    with pytest.raises(ValueError, match="use_cws needs `observed`"):
        model.predict(batch["scene"], batch["observed_maps"])


def test_predictor_bias_prior_starts_below_the_bce_plateau(kind):
    """Default init: loss ~ 2 * loss_scale * ln 2 (all logits ~0); the prior -log(H*W) starts far below it."""
    default = tiny_model(kind)
    batch = make_batch(default, batch=2, height=32, width=32)
    primed = tiny_model(kind, predictor_bias_init=-torch.log(torch.tensor(32.0 * 32.0)).item())
    for decoder in (primed.goal_decoder, primed.traj_decoder):
        assert torch.allclose(decoder.predictor.bias, torch.full_like(decoder.predictor.bias, -6.9315), atol=1e-4)
    assert not torch.allclose(default.goal_decoder.predictor.bias, primed.goal_decoder.predictor.bias)
    args = (batch["scene"], batch["observed_maps"])
    plateau = 2 * default.config.loss_scale * torch.log(torch.tensor(2.0))
    assert abs(default(*args, future=batch["future"]).loss - plateau) < 0.1 * plateau
    assert primed(*args, future=batch["future"]).loss < 0.1 * plateau


@pytest.mark.parametrize("preset", ["sdd_shortterm", "sdd_longterm"])
def test_channels_last_model_runs_every_conv_in_that_layout_with_the_same_results(kind, preset):
    model = tiny_model(kind, preset)
    batch = make_batch(model, batch=3)
    inputs = (batch["scene"][:1], batch["observed_maps"], batch["future"])
    reference = model(*inputs)
    reference.loss.backward()
    reference_grads = {name: p.grad.clone() for name, p in model.named_parameters()}
    model.zero_grad()

    model.to(memory_format=torch.channels_last)
    assert model.memory_format == torch.channels_last
    layouts = []
    for module in model.modules():
        if isinstance(module, torch.nn.Conv2d):
            module.register_forward_hook(
                lambda m, args, out: layouts.append(args[0].is_contiguous(memory_format=torch.channels_last))
            )
    out = model(*inputs)
    out.loss.backward()
    assert layouts and all(layouts)  # no conv got an NCHW input (each would be copied to NHWC first)
    assert torch.allclose(out.loss, reference.loss, rtol=1e-5)
    assert torch.allclose(out.goal_logits, reference.goal_logits, atol=1e-4)
    for name, p in model.named_parameters():
        assert torch.allclose(p.grad, reference_grads[name], rtol=1e-3, atol=1e-4), name
    generator = torch.Generator().manual_seed(0)
    predicted = model.predict(batch["scene"], batch["observed_maps"], batch["observed"], generator=generator)
    assert predicted.trajectories.shape[:2] == (3, model.config.num_goals)


def test_default_layout_is_contiguous(kind):
    assert tiny_model(kind).memory_format == torch.contiguous_format


@pytest.mark.parametrize("channels", [1, 3])
@pytest.mark.parametrize("layout", [torch.contiguous_format, torch.channels_last])
def test_waypoint_pyramid_averages_blocks_of_powers_of_two_into_the_requested_layout(channels, layout):
    maps = torch.rand(2, channels, 64, 32, dtype=torch.float64)
    levels = waypoint_pyramid(maps, 4, layout)
    assert len(levels) == 4
    for i, level in enumerate(levels):
        blocks = maps.unflatten(2, (-1, 2**i)).unflatten(4, (-1, 2**i))  # (B, C, H / 2^i, 2^i, W / 2^i, 2^i)
        assert torch.allclose(level, blocks.mean((3, 5)), rtol=0, atol=1e-12)
        # the strides themselves: a one-channel map is "contiguous" in both layouts, with different strides
        assert level.stride() == torch.empty(level.shape, memory_format=layout).stride(), (i, level.stride())
