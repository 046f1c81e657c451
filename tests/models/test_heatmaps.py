"""Heatmap conventions of the authors' Y-Net code: distance maps, Gaussian targets, crops."""

import pytest
import torch

from peft_motion.models.ynet.heatmaps import (
    crop_heatmaps,
    default_template_size,
    distance_template,
    gaussian_template,
    paste_heatmaps,
    support_box,
)


def test_default_template_size_follows_4200_times_resize():
    assert default_template_size(0.25) == 1050
    assert default_template_size(0.33) == 1386


def test_distance_template_is_zero_at_centre_and_two_at_corner():
    template = distance_template(101)
    assert template[50, 50] == 0
    assert torch.isclose(template.max(), torch.tensor(2.0))
    assert torch.isclose(template[0, 0], torch.tensor(2.0))
    assert template[50, 0] < template[0, 0]


def test_gaussian_template_sums_to_one_with_peak_at_centre():
    template = gaussian_template(200, kernel_length=31, sigma=4.0)
    assert torch.isclose(template.sum(), torch.tensor(1.0), atol=1e-5)
    assert torch.equal(torch.tensor(divmod(int(template.argmax()), 200)), torch.tensor([100, 100]))
    assert abs(template.max().item() - 1 / (2 * torch.pi * 16)) < 1e-3


def test_crop_places_template_centre_on_rounded_point():
    template = distance_template(401)
    xy = torch.tensor([[[10.4, 20.6], [63.0, 0.0]], [[0.0, 47.0], [31.5, 31.5]]])
    maps = crop_heatmaps(template, xy, height=48, width=64)
    assert maps.shape == (2, 2, 48, 64)
    flat = maps.flatten(-2).argmin(-1)
    rows, cols = flat // 64, flat % 64
    expected = torch.round(xy).long()
    assert torch.equal(cols, expected[..., 0])
    assert torch.equal(rows, expected[..., 1])
    assert torch.all(maps.flatten(-2).min(-1).values == 0)


def test_crop_of_gaussian_template_sums_to_one_inside_the_scene():
    maps = crop_heatmaps(gaussian_template(301), torch.tensor([[40.0, 30.0], [70.2, 50.7]]), 96, 128)
    assert torch.allclose(maps.sum((-2, -1)), torch.ones(2), atol=1e-5)


def test_crop_matches_a_sliced_window():
    template = torch.arange(81.0 * 81).view(81, 81)
    maps = crop_heatmaps(template, torch.tensor([5.0, 7.0]), 10, 12)
    assert torch.equal(maps, template[40 - 7 : 40 - 7 + 10, 40 - 5 : 40 - 5 + 12])


@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_crop_rejects_non_finite_coordinates(bad):
    with pytest.raises(ValueError, match="NaN or inf"):
        crop_heatmaps(distance_template(65), torch.tensor([[1.0, bad]]), 8, 8)


def test_crop_rejects_wrong_xy_shape():
    with pytest.raises(ValueError, match=r"\(\.\.\., 2\)"):
        crop_heatmaps(distance_template(65), torch.zeros(3, 3), 8, 8)


@pytest.mark.parametrize("size, kernel_length", [(1050, 31), (64, 31), (40, 8)])
@pytest.mark.parametrize("lead", [(7,), (2, 3)])
def test_paste_equals_the_crop_of_a_template_with_a_zero_border(size, kernel_length, lead):
    template = gaussian_template(size, kernel_length, 4.0)
    box = support_box(template)
    low = size // 2 - kernel_length // 2
    assert box == (low, low, low + kernel_length, low + kernel_length)
    generator = torch.Generator().manual_seed(0)
    # inside, on and across the borders, and far outside the 48 x 40 maps
    xy = torch.rand(*lead, 2, generator=generator) * torch.tensor([2 * 40.0, 2 * 48.0]) - torch.tensor([20.0, 24.0])
    xy.view(-1, 2)[0] = torch.tensor([-3000.0, 5000.0])
    torch.testing.assert_close(
        paste_heatmaps(template, box, xy, 48, 40), crop_heatmaps(template, xy, 48, 40), rtol=0, atol=0
    )


def test_paste_keeps_the_layout_of_like_and_checks_its_input():
    template = gaussian_template(200, 31, 4.0)
    xy = torch.tensor([[[10.0, 12.0], [30.0, 5.0], [0.0, 0.0]], [[47.0, 39.0], [-5.0, 20.0], [25.0, 25.0]]])
    like = torch.empty(2, 3, 40, 48).to(memory_format=torch.channels_last)
    maps = paste_heatmaps(template, support_box(template), xy, 40, 48, like=like)
    assert maps.is_contiguous(memory_format=torch.channels_last)
    torch.testing.assert_close(maps, crop_heatmaps(template, xy, 40, 48), rtol=0, atol=0)
    with pytest.raises(ValueError, match="NaN or inf"):
        paste_heatmaps(template, support_box(template), torch.tensor([[float("nan"), 1.0]]), 40, 48)
    with pytest.raises(ValueError, match=r"\(\.\.\., 2\)"):
        paste_heatmaps(template, support_box(template), torch.zeros(3, 3), 40, 48)


def test_support_box_is_none_where_the_template_reaches_its_border():
    assert support_box(distance_template(64)) is None
    assert support_box(gaussian_template(31, 31, 4.0)) is None
    assert support_box(torch.zeros(9, 9)) == (0, 0, 0, 0)
