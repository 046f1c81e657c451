"""Scene inputs: semantic maps at model resolution, padding, crop mode and the ×8 rotation/flip.

A scene map is a float32 tensor (C, H, W) in *model pixels* (original pixels × `resize_factor`), padded
bottom/right with zeros to a multiple of 32. It comes from

- a label mask (`masks/<scene>_<N>_mask.png` for SDD: one channel of class ids) → one-hot over
  `num_classes` (6) channels — the default; or
- a scene image (`reference.jpg`, inD `XX_background.png`) through a segmentation network, any callable
  `(1, 3, H, W) -> (1, C, H, W)` (:class:`SegmentationNetwork`), e.g. the authors' smp checkpoint via
  :func:`load_smp_segmentation`.

Images are resized with `INTER_AREA`, masks with `INTER_NEAREST` (as the authors). Everything here is
dataset-independent: readers only say which file belongs to which scene id (:meth:`SceneMaps.sdd` is the
SDD layout; other readers build a :class:`SceneMaps` from their own paths).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, Protocol, runtime_checkable

import cv2
import numpy as np
import torch
from torch import Tensor

from ..errors import DataError, DataFileNotFoundError, UnsafeFileError
from .cache import cache_key, load_npz, resolve_cache_dir, save_npz


NUM_SEMANTIC_CLASSES = 6
DIVISION_FACTOR = 32  # 2 ** len(encoder_channels)
SDD_RESIZE_FACTOR = 0.25
IND_RESIZE_FACTOR = 0.33
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


@runtime_checkable
class SegmentationNetwork(Protocol):
    """Anything mapping a normalised image batch (1, 3, H, W) to class scores (1, C, H, W)."""

    def __call__(self, image: Tensor) -> Tensor: ...


@dataclass
class SceneMap:
    """A scene input at model resolution.

    Attributes:
        tensor (`Tensor`, (C, H, W) float32): semantic map, H and W multiples of 32.
        resize_factor (`float`): model pixels per original pixel.
        original_size (`tuple[int, int]`): (height, width) of the source file in original pixels.
    """

    tensor: Tensor
    resize_factor: float
    original_size: tuple[int, int]


def read_mask(path: str | os.PathLike) -> np.ndarray:
    """A label mask as (H, W) uint8 class ids."""
    mask = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if mask is None:
        why = "not an image (a one-channel 8-bit PNG expected)" if Path(path).is_file() else "no such file"
        raise DataFileNotFoundError(f"Cannot read the semantic mask {path}: {why}.")
    if mask.ndim != 2:
        raise DataError(f"{path}: a semantic mask must have one channel of class ids, got shape {mask.shape}.")
    if mask.dtype != np.uint8:
        raise DataError(f"{path}: a semantic mask must hold 8-bit class ids, got {mask.dtype} pixels.")
    return mask


def read_image(path: str | os.PathLike) -> np.ndarray:
    """A scene image as (H, W, 3) uint8, in OpenCV's BGR order."""
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise DataFileNotFoundError(f"Cannot read the scene image {path} (missing or not an image).")
    return image


def resize(array: np.ndarray, factor: float, *, nearest: bool) -> np.ndarray:
    """`cv2.resize` by `factor` on both axes: `INTER_NEAREST` for label maps, `INTER_AREA` for images."""
    if factor <= 0:
        raise DataError(f"resize_factor must be > 0, got {factor}.")
    interpolation = cv2.INTER_NEAREST if nearest else cv2.INTER_AREA
    return cv2.resize(array, (0, 0), fx=factor, fy=factor, interpolation=interpolation)


def pad_to_multiple(array: np.ndarray | Tensor, multiple: int = DIVISION_FACTOR):
    """Zero-pad the last two axes (H, W) bottom/right up to multiples of `multiple`."""
    height, width = array.shape[-2:]
    pad_h, pad_w = -height % multiple, -width % multiple
    if isinstance(array, Tensor):
        return torch.nn.functional.pad(array, (0, pad_w, 0, pad_h))
    return np.pad(array, [(0, 0)] * (array.ndim - 2) + [(0, pad_h), (0, pad_w)])


def one_hot(mask: np.ndarray, num_classes: int = NUM_SEMANTIC_CLASSES, source: str = "mask") -> np.ndarray:
    """(H, W) class ids → (num_classes, H, W) float32 one-hot."""
    if mask.size and int(mask.max()) >= num_classes:
        raise DataError(f"{source}: class id {int(mask.max())} found, expected ids in [0, {num_classes - 1}].")
    return (mask[None] == np.arange(num_classes, dtype=mask.dtype)[:, None, None]).astype(np.float32)


def semantic_map_from_mask(
    path: str | os.PathLike, resize_factor: float, num_classes: int = NUM_SEMANTIC_CLASSES
) -> SceneMap:
    """Label mask file → one-hot scene map, resized (nearest) and padded."""
    mask = read_mask(path)
    scene = pad_to_multiple(one_hot(resize(mask, resize_factor, nearest=True), num_classes, source=str(path)))
    return SceneMap(torch.from_numpy(scene), resize_factor, tuple(mask.shape))


def semantic_map_from_image(
    path: str | os.PathLike, resize_factor: float, network: SegmentationNetwork, *, rgb: bool = False
) -> SceneMap:
    """Scene image → `network` output, as the authors: resize (area), pad, /255, ImageNet mean/std.

    `rgb=False` feeds OpenCV's BGR order unchanged, as the authors' code (and checkpoints) do.
    """
    image = read_image(path)
    if rgb:
        image = image[..., ::-1]
    resized = pad_to_multiple(resize(image, resize_factor, nearest=False).transpose(2, 0, 1))
    mean = np.asarray(IMAGENET_MEAN, dtype=np.float32)[:, None, None]
    std = np.asarray(IMAGENET_STD, dtype=np.float32)[:, None, None]
    batch = torch.from_numpy((resized.astype(np.float32) / 255.0 - mean) / std)[None]
    if isinstance(network, torch.nn.Module):
        network.eval()
        batch = batch.to(next(network.parameters(), torch.empty(0)).device)
    with torch.inference_mode():
        scores = network(batch)
    if scores.ndim != 4 or scores.shape[0] != 1 or scores.shape[2:] != batch.shape[2:]:
        raise DataError(
            f"Segmentation network output for {path} must be (1, C, {batch.shape[2]}, {batch.shape[3]}), "
            f"got {tuple(scores.shape)}."
        )
    return SceneMap(scores[0].detach().float().cpu().clone(), resize_factor, tuple(image.shape[:2]))


def load_smp_segmentation(path: str | os.PathLike, *, trust_pickle: bool = False, **unet_kwargs) -> torch.nn.Module:
    """The authors' segmentation checkpoint (`sdd_segmentation.pth`, a segmentation-models-pytorch model).

    A state dict is loaded safely (`weights_only=True`) into `smp.Unet(**unet_kwargs)` (default ResNet-101
    encoder, 6 classes). The authors ship a whole pickled model, which only loads with `trust_pickle=True`
    (arbitrary code execution: use it only for files you trust).
    """
    try:
        import segmentation_models_pytorch as smp
    except ImportError as error:
        raise ImportError(
            "Loading the authors' segmentation checkpoint needs segmentation-models-pytorch: "
            "pip install 'peft_motion[segmentation]'."
        ) from error
    try:
        loaded = torch.load(path, map_location="cpu", weights_only=not trust_pickle)
    except Exception as error:
        if trust_pickle:
            raise
        raise UnsafeFileError(
            f"{path} is not a plain state dict (the authors' file is a pickled smp model); pass "
            "trust_pickle=True to unpickle it if you trust its source."
        ) from error
    if isinstance(loaded, torch.nn.Module):
        return loaded.eval()
    kwargs = {"encoder_name": "resnet101", "encoder_weights": None, "classes": NUM_SEMANTIC_CLASSES} | unet_kwargs
    model = smp.Unet(**kwargs)
    model.load_state_dict(loaded)
    return model.eval()


class SceneMaps(Mapping):
    """Scene id → :class:`SceneMap`, built on first access and kept in memory.

    Args:
        sources: scene id → mask or image file.
        resize_factor: model pixels per original pixel (0.25 SDD, 0.33 inD).
        kind: `"mask"` (one-hot of class ids) or `"image"` (through `segmentation`).
        segmentation: the network for `kind="image"`.
        num_classes: one-hot channels for masks.
        cache_dir: on-disk cache of segmentation outputs (keyed on the image file, the factor and
            `segmentation_id`); `None` keeps them in memory only. Masks are cheap and never cached on disk.
        segmentation_id: a name identifying the network's weights, required to cache its outputs on disk.
    """

    def __init__(
        self,
        sources: Mapping[str, str | os.PathLike],
        resize_factor: float,
        kind: Literal["mask", "image"] = "mask",
        segmentation: SegmentationNetwork | None = None,
        num_classes: int = NUM_SEMANTIC_CLASSES,
        cache_dir: str | os.PathLike | None = None,
        segmentation_id: str | None = None,
        rgb: bool = False,
    ):
        if kind not in ("mask", "image"):
            raise DataError(f"kind must be 'mask' or 'image', got {kind!r}.")
        if kind == "image" and segmentation is None:
            raise DataError("kind='image' needs a segmentation network (see load_smp_segmentation).")
        missing = {sid: str(p) for sid, p in sources.items() if not Path(p).is_file()}
        if missing:
            raise DataFileNotFoundError(f"Missing scene {kind} file(s): {missing}.")
        self.sources = {sid: Path(p) for sid, p in sources.items()}
        self.resize_factor = resize_factor
        self.kind = kind
        self.segmentation = segmentation
        self.num_classes = num_classes
        self.cache_dir = resolve_cache_dir(cache_dir) if segmentation_id else None
        self.segmentation_id = segmentation_id
        self.rgb = rgb
        self._maps: dict[str, SceneMap] = {}

    @classmethod
    def sdd(
        cls,
        root: str | os.PathLike,
        scene_ids,
        resize_factor: float = SDD_RESIZE_FACTOR,
        kind: Literal["mask", "image"] = "mask",
        **kwargs,
    ) -> SceneMaps:
        """SDD scene maps: `root/masks/<scene_id>_mask.png` or `root/annotations/<scene>/video<N>/reference.jpg`."""
        root = Path(root)
        sources = {sid: sdd_scene_file(root, sid, kind) for sid in sorted(set(scene_ids))}
        missing = sorted(sid for sid, path in sources.items() if not path.is_file())
        if missing:
            where = root / "masks" if kind == "mask" else root / "annotations"
            hint = "; use kind='image' with a segmentation network for videos without a mask" if kind == "mask" else ""
            raise DataFileNotFoundError(
                f"No SDD scene {kind} for {', '.join(missing)} under {where} "
                f"(expected {sources[missing[0]].relative_to(root)}){hint}."
            )
        return cls(sources, resize_factor, kind=kind, **kwargs)

    def __getitem__(self, scene_id: str) -> SceneMap:
        if scene_id not in self._maps:
            if scene_id not in self.sources:
                raise KeyError(f"No scene map source for scene {scene_id!r}; known: {sorted(self.sources)}.")
            self._maps[scene_id] = self._build(self.sources[scene_id])
        return self._maps[scene_id]

    def __iter__(self):
        return iter(self.sources)

    def __len__(self) -> int:
        return len(self.sources)

    def _build(self, path: Path) -> SceneMap:
        if self.kind == "mask":
            return semantic_map_from_mask(path, self.resize_factor, self.num_classes)
        entry = None
        if self.cache_dir is not None:
            key = cache_key([path], factor=self.resize_factor, network=self.segmentation_id, rgb=self.rgb)
            entry = self.cache_dir / "scenes" / f"{path.stem}-{key}.npz"
            cached = load_npz(entry)
            if cached is not None:
                return SceneMap(torch.from_numpy(cached["tensor"]), self.resize_factor, tuple(cached["original_size"]))
        scene = semantic_map_from_image(path, self.resize_factor, self.segmentation, rgb=self.rgb)
        if entry is not None:
            save_npz(entry, {"tensor": scene.tensor.numpy(), "original_size": np.asarray(scene.original_size)})
        return scene


def sdd_scene_file(root: str | os.PathLike, scene_id: str, kind: Literal["mask", "image"] = "mask") -> Path:
    """Path of an SDD video's mask (`masks/<scene_id>_mask.png`) or reference image."""
    root = Path(root)
    if kind == "mask":
        return root / "masks" / f"{scene_id}_mask.png"
    scene, _, video = scene_id.rpartition("_")
    return root / "annotations" / scene / f"video{video}" / "reference.jpg"


def crop(scene: Tensor, center_xy, size: int) -> tuple[Tensor, np.ndarray]:
    """A `size × size` window of `scene` (C, H, W) centred on `round(center_xy)`, zeros outside.

    Returns the crop and its origin `(x0, y0)` in the scene's pixels: crop coordinates = scene coordinates − origin.
    """
    if size % DIVISION_FACTOR:
        raise DataError(f"crop size must be a multiple of {DIVISION_FACTOR}, got {size}.")
    origin = np.round(np.asarray(center_xy, dtype=np.float64)).astype(np.int64) - size // 2
    height, width = scene.shape[-2:]
    out = scene.new_zeros((scene.shape[0], size, size))
    x0, y0 = int(origin[0]), int(origin[1])
    src_x, src_y = slice(max(x0, 0), min(x0 + size, width)), slice(max(y0, 0), min(y0 + size, height))
    if src_x.start < src_x.stop and src_y.start < src_y.stop:
        out[:, src_y.start - y0 : src_y.stop - y0, src_x.start - x0 : src_x.stop - x0] = scene[:, src_y, src_x]
    return out, origin.astype(np.float32)


NUM_TRANSFORMS = 8  # rotations by 0/90/180/270 degrees, each with and without a left-right flip


def rotate_flip(scene: Tensor, xy: Tensor, transform: int) -> tuple[Tensor, Tensor]:
    """Apply one of the 8 augmentations to a scene (C, H, W) and its coordinates (..., 2) together.

    `transform % 4` quarter turns counter-clockwise (as `torch.rot90`), then a left-right flip if
    `transform >= 4`. Pixel centres are at integer coordinates, so a point stays on the same pixel content.
    """
    if not 0 <= transform < NUM_TRANSFORMS:
        raise DataError(f"transform must be in [0, {NUM_TRANSFORMS - 1}], got {transform}.")
    x, y = xy[..., 0], xy[..., 1]
    quarter_turns = transform % 4
    height, width = scene.shape[-2:]
    for _ in range(quarter_turns):  # at most 3 steps on the coordinates; the image turns once below
        x, y = y, (width - 1) - x
        height, width = width, height
    scene = torch.rot90(scene, quarter_turns, dims=(-2, -1))
    if transform >= 4:
        scene = torch.flip(scene, dims=(-1,))
        x = (scene.shape[-1] - 1) - x
    return scene, torch.stack([x, y], dim=-1)
