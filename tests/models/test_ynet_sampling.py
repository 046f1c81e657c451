"""Softargmax, multinomial sampling, batched k-means, TTST and CWS."""

import math

import pytest
import torch

from peft_motion.models.ynet.sampling import (
    cws_gaussian,
    cws_waypoints,
    expected_position,
    kmeans,
    sample_positions,
    softargmax,
    ttst_goals,
)


def _seeded(seed=0):
    return torch.Generator().manual_seed(seed)


def test_softargmax_follows_the_kornia_formula_in_xy_order():
    logits = torch.randn(3, 2, 8, 12, generator=_seeded())
    flat = logits.flatten(-2)
    weights = torch.exp(flat - flat.max(-1, keepdim=True).values)
    weights = weights / (weights.sum(-1, keepdim=True) + 1e-6)
    xs = torch.arange(12.0).repeat(8)
    ys = torch.arange(8.0).repeat_interleave(12)
    expected = torch.stack([(weights * xs).sum(-1), (weights * ys).sum(-1)], -1)
    assert torch.allclose(softargmax(logits), expected, atol=1e-5)


def test_softargmax_of_a_sharp_peak_is_the_peak():
    logits = torch.full((1, 16, 20), -50.0)
    logits[0, 5, 13] = 50.0
    assert torch.allclose(softargmax(logits), torch.tensor([[13.0, 5.0]]), atol=1e-4)


def test_samples_map_flat_index_to_x_column_y_row():
    probabilities = torch.zeros(2, 6, 9)
    probabilities[0, 4, 7] = 1.0
    probabilities[1, 0, 2] = 1.0
    samples = sample_positions(probabilities, 3, replacement=True, generator=_seeded())
    assert samples.shape == (2, 3, 2)
    assert torch.equal(samples[0], torch.tensor([[7.0, 4.0]] * 3))
    assert torch.equal(samples[1], torch.tensor([[2.0, 0.0]] * 3))


def test_samples_without_replacement_are_distinct_and_seeded():
    probabilities = torch.rand(4, 10, 10, generator=_seeded(1))
    first = sample_positions(probabilities, 20, generator=_seeded(3))
    assert torch.equal(first, sample_positions(probabilities, 20, generator=_seeded(3)))
    assert not torch.equal(first, sample_positions(probabilities, 20, generator=_seeded(4)))
    for agent in first:
        assert len({tuple(p.tolist()) for p in agent}) == 20


def test_relative_threshold_drops_low_pixels():
    probabilities = torch.full((1, 4, 4), 0.001)
    probabilities[0, 1, 2] = 1.0
    samples = sample_positions(probabilities, 50, replacement=True, rel_threshold=0.01, generator=_seeded())
    assert torch.equal(samples.unique(dim=1), torch.tensor([[[2.0, 1.0]]]))


def test_batched_kmeans_returns_fixed_points_per_agent():
    points = torch.rand(3, 200, 2, generator=_seeded(0)) * 50
    found = kmeans(points, 4, tol=1e-8, generator=_seeded(5))
    assert found.shape == (3, 4, 2)
    assignment = torch.cdist(points, found).argmin(-1)
    for agent in range(3):
        means = torch.stack([points[agent][assignment[agent] == c].mean(0) for c in range(4)])
        assert torch.allclose(means, found[agent], atol=1e-4)
    assert torch.equal(found, kmeans(points, 4, tol=1e-8, generator=_seeded(5)))


def test_batched_kmeans_separates_two_distant_clusters():
    centres = torch.tensor([[[0.0, 0.0], [60.0, 40.0]], [[10.0, 90.0], [90.0, 10.0]]])
    points = (centres[:, :, None] + torch.randn(2, 2, 100, 2, generator=_seeded(1))).flatten(1, 2)
    found = kmeans(points, 2, generator=_seeded(2))
    for agent in range(2):
        assert torch.cdist(centres[agent], found[agent]).min(dim=1).values.max() < 1.0


def test_kmeans_rejects_more_clusters_than_points():
    with pytest.raises(ValueError, match="num_clusters=5 exceeds the 3 points"):
        kmeans(torch.zeros(1, 3, 2), 5)


def test_ttst_returns_softargmax_then_cluster_centres():
    logits = torch.randn(3, 16, 16, generator=_seeded(2))
    goals = ttst_goals(logits, torch.sigmoid(logits), 20, rel_threshold=0.01, num_samples=400, generator=_seeded(1))
    assert goals.shape == (3, 20, 2)
    assert torch.allclose(goals[:, 0], softargmax(logits))
    again = ttst_goals(logits, torch.sigmoid(logits), 20, rel_threshold=0.01, num_samples=400, generator=_seeded(1))
    assert torch.equal(goals, again)
    assert ((goals >= 0) & (goals <= 15)).all()


def test_cws_gaussian_sums_to_one_and_peaks_at_the_mean():
    mean = torch.tensor([[20.0, 12.0], [5.0, 30.0]])
    direction = torch.tensor([[10.0, 0.0], [0.0, -6.0]])
    kernel = cws_gaussian(mean, direction, torch.tensor([6.0, 5.0]), 2.0, True, 40, 48)
    assert kernel.shape == (2, 40, 48)
    assert torch.allclose(kernel.sum((-2, -1)), torch.ones(2), atol=1e-5)
    peak = torch.stack([kernel.flatten(-2).argmax(-1) % 48, kernel.flatten(-2).argmax(-1) // 48], -1).float()
    assert (peak - mean).abs().max() <= 1.5


def test_cws_gaussian_matches_the_authors_rotated_covariance():
    mean, direction = torch.tensor([15.0, 10.0]), torch.tensor([3.0, 4.0])
    kernel = cws_gaussian(mean[None], direction[None], torch.tensor([6.0]), 2.0, True, 24, 32)[0]
    ys = torch.linspace(0, 24, 24) - mean[1]
    xs = torch.linspace(0, 32, 32) - mean[0]
    grid = torch.stack(torch.meshgrid(ys, xs, indexing="ij")[::-1], -1)
    angle = math.atan2(3.0, 4.0)
    rotation = torch.tensor([[0.0, -1.0], [1.0, 0.0]]) @ torch.tensor(
        [[math.cos(angle), math.sin(angle)], [-math.sin(angle), math.cos(angle)]]
    )
    spread = (5.0 + 5) / 6.0
    covariance = rotation @ torch.diag(torch.tensor([(spread / 2) ** 2, spread**2])) @ rotation.T
    expected = torch.exp(-0.5 * ((grid @ torch.linalg.inv(covariance)) * grid).sum(-1))
    assert torch.allclose(kernel, expected / expected.sum(), atol=1e-6)


def test_cws_first_trajectory_is_deterministic_and_later_ones_are_sampled():
    probabilities = torch.rand(2, 1, 32, 32, generator=_seeded(6))
    goals = torch.tensor([[[20.0, 20.0], [10.0, 5.0]], [[3.0, 30.0], [25.0, 8.0]]]).repeat(1, 2, 1)  # K_e=2, K_a=2
    last = torch.tensor([[5.0, 5.0], [16.0, 16.0]])
    run = lambda seed: cws_waypoints(  # noqa: E731
        goals, last, probabilities, 2, sigma_factor=6.0, ratio=2.0, rot=True, generator=_seeded(seed)
    )
    a, b = run(0), run(1)
    assert a.shape == (2, 4, 2, 2)
    assert torch.equal(a[:, :, -1], goals)
    assert torch.equal(a[:, :2], b[:, :2])
    assert torch.equal(a, run(0))
    assert not torch.equal(a[:, 2:, 0], b[:, 2:, 0])
    assert torch.equal(a[:, 2:, 0], a[:, 2:, 0].round())


def test_expected_position_of_a_point_mass():
    mass = torch.zeros(1, 5, 7)
    mass[0, 3, 6] = 1.0
    assert torch.equal(expected_position(mass), torch.tensor([[6.0, 3.0]]))
