"""Scene inputs: one-hot masks, resize and pad, segmentation path, missing files, crops, rotations/flips."""

from __future__ import annotations

import sys

import cv2
import numpy as np
import pytest
import torch

from peft_motion.data import scenes
from peft_motion.data.scenes import (
    SceneMaps,
    crop,
    one_hot,
    pad_to_multiple,
    rotate_flip,
    semantic_map_from_image,
    semantic_map_from_mask,
)


def test_one_hot_puts_each_class_id_in_its_channel():
    mask = np.array([[0, 1, 5], [2, 2, 3]], dtype=np.uint8)
    hot = one_hot(mask, 6)
    assert hot.shape == (6, 2, 3) and hot.dtype == np.float32
    np.testing.assert_array_equal(hot.sum(0), 1)
    np.testing.assert_array_equal(hot.argmax(0), mask)


def test_one_hot_rejects_class_ids_beyond_the_channels():
    with pytest.raises(ValueError, match="m.png: class id 7 found, expected ids in \\[0, 5\\]"):
        one_hot(np.array([[7]], dtype=np.uint8), 6, source="m.png")


def test_pad_to_multiple_of_32_adds_zeros_bottom_right_only():
    array = np.ones((2, 33, 64), dtype=np.float32)
    padded = pad_to_multiple(array)
    assert padded.shape == (2, 64, 64)
    assert padded[:, :33].all() and not padded[:, 33:].any()
    tensor = pad_to_multiple(torch.ones(1, 31, 1))
    assert tuple(tensor.shape) == (1, 32, 32) and tensor[0, :31, :1].all() and tensor.sum() == 31


def test_mask_map_is_resized_nearest_one_hot_and_padded(tmp_path):
    height, width = 403, 250
    rows, cols = np.mgrid[:height, :width]
    mask = (1 + (rows // 37 + cols // 23) % 5).astype(np.uint8)  # ids 1..5 in blocks
    path = tmp_path / "m_mask.png"
    cv2.imwrite(str(path), mask)
    scene = semantic_map_from_mask(path, 0.25)
    small_h, small_w = round(height * 0.25), round(width * 0.25)
    assert tuple(scene.tensor.shape) == (6, -(-small_h // 32) * 32, -(-small_w // 32) * 32)
    assert scene.original_size == (height, width) and scene.resize_factor == 0.25
    body = scene.tensor[:, :small_h, :small_w]
    torch.testing.assert_close(body.sum(0), torch.ones(small_h, small_w))  # one class per real pixel
    assert scene.tensor[:, small_h:].sum() == 0 and scene.tensor[:, :, small_w:].sum() == 0  # padding is empty
    assert set(body.argmax(0).unique().tolist()) <= {1, 2, 3, 4, 5}  # nearest: no blended ids
    # a pixel deep inside a block keeps its class at the scaled position
    y, x = 37 * 4 + 18, 23 * 6 + 11
    assert body[:, round(y * 0.25), round(x * 0.25)].argmax() == mask[y, x]


def test_image_map_feeds_the_normalised_padded_image_to_the_network(tmp_path):
    image = np.full((70, 90, 3), 128, dtype=np.uint8)
    image[..., 0] = 255  # BGR: blue channel saturated
    path = tmp_path / "reference.jpg"
    cv2.imwrite(str(path), image, [cv2.IMWRITE_JPEG_QUALITY, 100])
    seen = {}

    def network(batch):
        seen["batch"] = batch
        return torch.cat([batch, -batch], dim=1)  # 6 "classes"

    scene = semantic_map_from_image(path, 0.5, network)
    batch = seen["batch"]
    assert tuple(batch.shape) == (1, 3, 64, 64)
    mean, std = torch.tensor(scenes.IMAGENET_MEAN), torch.tensor(scenes.IMAGENET_STD)
    inside = batch[0, :, 10, 10]
    torch.testing.assert_close(inside, (torch.tensor([255, 128, 128]) / 255 - mean) / std, atol=0.03, rtol=0)
    torch.testing.assert_close(batch[0, :, 63, 63], -mean / std)  # padding added before normalising (authors)
    assert tuple(scene.tensor.shape) == (6, 64, 64) and scene.original_size == (70, 90)
    semantic_map_from_image(path, 0.5, network, rgb=True)
    torch.testing.assert_close(seen["batch"][0, 0, 10, 10], (128 / 255 - mean[0]) / std[0], atol=0.03, rtol=0)


def test_image_map_rejects_a_network_output_of_the_wrong_size(tmp_path):
    path = tmp_path / "reference.jpg"
    cv2.imwrite(str(path), np.zeros((40, 40, 3), dtype=np.uint8))
    with pytest.raises(ValueError, match=r"must be \(1, C, 32, 32\), got \(1, 6, 16, 16\)"):
        semantic_map_from_image(path, 0.5, lambda batch: torch.zeros(1, 6, 16, 16))


def test_video_without_mask_gets_a_clear_message(sdd_world):
    (sdd_world / "masks" / "beta_1_mask.png").unlink()
    with pytest.raises(FileNotFoundError, match=r"No SDD scene mask for beta_1 .*masks/beta_1_mask.png.*kind='image'"):
        SceneMaps.sdd(sdd_world, ["alpha_0", "beta_1"])
    maps = SceneMaps.sdd(
        sdd_world, ["alpha_0", "beta_1"], kind="image", segmentation=lambda b: b[:, :1].repeat(1, 6, 1, 1)
    )
    assert maps["beta_1"].tensor.shape[0] == 6


def test_unreadable_mask_names_the_file(tmp_path):
    path = tmp_path / "broken_mask.png"
    path.write_bytes(b"not a png")
    with pytest.raises(FileNotFoundError, match="broken_mask.png"):
        semantic_map_from_mask(path, 0.25)


def test_scene_maps_build_once_and_cache_segmentation_on_disk(sdd_world, tmp_path):
    calls = []

    def network(batch):
        calls.append(batch.shape)
        return batch.mean(1, keepdim=True).repeat(1, 6, 1, 1)

    kwargs = {"kind": "image", "segmentation": network, "cache_dir": tmp_path / "c", "segmentation_id": "toy-v1"}
    first = SceneMaps.sdd(sdd_world, ["alpha_0", "alpha_3"], **kwargs)
    a = first["alpha_0"]
    assert first["alpha_0"] is a and len(calls) == 1  # memory cache
    second = SceneMaps.sdd(sdd_world, ["alpha_0", "alpha_3"], **kwargs)
    torch.testing.assert_close(second["alpha_0"].tensor, a.tensor)
    assert len(calls) == 1  # disk cache hit, the network did not run again
    SceneMaps.sdd(sdd_world, ["alpha_0"], **{**kwargs, "segmentation_id": "toy-v2"})["alpha_0"]
    assert len(calls) == 2  # another network id is another entry


def test_smp_loader_without_the_package_says_how_to_install(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "segmentation_models_pytorch", None)
    with pytest.raises(ImportError, match=r"peft_motion\[segmentation\]"):
        scenes.load_smp_segmentation(tmp_path / "sdd_segmentation.pth")


def test_crop_is_centred_on_the_point_with_zeros_outside():
    scene = torch.arange(2 * 40 * 50, dtype=torch.float32).reshape(2, 40, 50) + 1
    window, origin = crop(scene, (10.4, 5.6), 32)
    np.testing.assert_array_equal(origin, [10 - 16, 6 - 16])
    assert tuple(window.shape) == (2, 32, 32)
    # crop pixel (x - x0, y - y0) holds scene pixel (x, y); outside the scene is zero
    assert window[1, 6 + 10, 10 + 6] == scene[1, 6, 10]
    assert window[:, :10, :].sum() == 0 and window[:, :, :6].sum() == 0
    np.testing.assert_array_equal(window[:, 10:, 6:], scene[:, :22, :26])
    with pytest.raises(ValueError, match="multiple of 32"):
        crop(scene, (0, 0), 50)


def test_every_rotation_and_flip_keeps_points_on_their_pixels():
    generator = torch.Generator().manual_seed(0)
    scene = torch.rand(3, 9, 14, generator=generator)
    points = torch.tensor([[0.0, 0.0], [13.0, 8.0], [5.0, 2.0], [2.0, 7.0]])
    values = scene[:, points[:, 1].long(), points[:, 0].long()]
    shapes = set()
    for transform in range(8):
        turned, moved = rotate_flip(scene, points, transform)
        torch.testing.assert_close(turned[:, moved[:, 1].long(), moved[:, 0].long()], values)
        shapes.add((tuple(turned.shape), tuple(moved.flatten().tolist())))
    assert len(shapes) == 8  # eight distinct transforms
    with pytest.raises(ValueError, match="transform must be in"):
        rotate_flip(scene, points, 8)


@pytest.mark.real_data
def test_real_masks_match_their_reference_images_and_hold_sdd_classes(real_sdd_root):
    checked = 0
    for mask_path in sorted((real_sdd_root / "masks").glob("*_mask.png")):
        scene_id = mask_path.name[: -len("_mask.png")]
        image_path = scenes.sdd_scene_file(real_sdd_root, scene_id, "image")
        if not image_path.exists():
            continue
        mask = scenes.read_mask(mask_path)
        assert mask.shape == scenes.read_image(image_path).shape[:2], scene_id
        assert set(np.unique(mask).tolist()) <= {1, 2, 3, 4, 5}
        checked += 1
    assert checked >= 10
    scene = SceneMaps.sdd(real_sdd_root, ["deathCircle_2"])["deathCircle_2"]
    assert tuple(scene.tensor.shape) == (6, 512, 384)  # 1959 x 1436 at 0.25 → 490 x 359 → padded
