"""The one heatmap builder: distance-map and Gaussian templates and their batched crops.

Conventions follow the authors' Y-Net code (``create_dist_mat``, ``create_gaussian_heatmap_template``,
``get_patch``): a large square template is built once and an ``H x W`` window is cropped from it so that
the template centre ``(size // 2, size // 2)`` lands on the rounded position of each point.
"""

from __future__ import annotations

import torch
from torch import Tensor


def default_template_size(resize_factor: float) -> int:
    """Template side used by the authors: ``int(4200 * resize_factor)`` (1050 for SDD, 1386 for inD)."""
    return int(4200 * resize_factor)


def distance_template(size: int) -> Tensor:
    """Euclidean distance to the centre ``size // 2``, scaled as ``dist / dist.max() * 2`` (0 at the centre, max 2)."""
    if size < 2:
        raise ValueError(f"distance_template: size must be >= 2, got {size}")
    coords = torch.arange(size, dtype=torch.float64) - size // 2
    dist = torch.sqrt(coords[:, None] ** 2 + coords[None, :] ** 2)
    return (dist / dist.max() * 2).to(torch.float32)


def gaussian_kernel(kernel_length: int = 31, sigma: float = 4.0) -> Tensor:
    """Isotropic Gaussian of side ``kernel_length`` and std ``sigma``, normalised to sum 1 (the authors' ``gkern``)."""
    axis = torch.linspace(-(kernel_length - 1) / 2.0, (kernel_length - 1) / 2.0, kernel_length, dtype=torch.float64)
    kernel = torch.exp(-0.5 * (axis[:, None] ** 2 + axis[None, :] ** 2) / sigma**2)
    return (kernel / kernel.sum()).to(torch.float32)


def gaussian_template(size: int, kernel_length: int = 31, sigma: float = 4.0) -> Tensor:
    """A ``size x size`` zero template with the sum-normalised Gaussian kernel pasted at its centre (sums to 1)."""
    if kernel_length > size:
        raise ValueError(f"gaussian_template: kernel_length {kernel_length} does not fit in a template of size {size}")
    template = torch.zeros(size, size)
    low = size // 2 - kernel_length // 2
    template[low : low + kernel_length, low : low + kernel_length] = gaussian_kernel(kernel_length, sigma)
    return template


def _rounded_pixels(caller: str, xy: Tensor, device: torch.device) -> Tensor:
    """``round(xy)`` as integer pixels on ``device``, after checking that ``xy`` is ``(..., 2)`` and finite."""
    if xy.shape[-1:] != (2,):
        raise ValueError(f"{caller}: xy must have shape (..., 2), got {tuple(xy.shape)}")
    if not torch.isfinite(xy).all():
        raise ValueError(f"{caller}: xy contains NaN or inf coordinates")
    return torch.round(xy.detach().to(device=device, dtype=torch.float64)).long()


def crop_heatmaps(template: Tensor, xy: Tensor, height: int, width: int) -> Tensor:
    """Crop ``height x width`` windows of ``template`` so that its centre lands on ``round(xy)``.

    Args:
        template: (S, S) template from :func:`distance_template` or :func:`gaussian_template`.
        xy: (..., 2) positions ``(x, y)`` in model pixels; must be finite.
        height, width: size of the output maps.

    Returns:
        (..., height, width) maps on the template's device and dtype. Pixels whose window reaches past the
        template border repeat the border value (0 for Gaussian templates); with the authors' template sizes
        this never happens for points inside the scene.
    """
    if template.ndim != 2 or template.shape[0] != template.shape[1]:
        raise ValueError(f"crop_heatmaps: template must be square (S, S), got shape {tuple(template.shape)}")
    pixel = _rounded_pixels("crop_heatmaps", xy, template.device)
    size = template.shape[0]
    centre = size // 2
    rows = centre - pixel[..., 1:2] + torch.arange(height, device=template.device)  # (..., H)
    cols = centre - pixel[..., 0:1] + torch.arange(width, device=template.device)  # (..., W)
    rows = rows.clamp_(0, size - 1)
    cols = cols.clamp_(0, size - 1)
    return template[rows[..., :, None], cols[..., None, :]]


def support_box(template: Tensor) -> tuple[int, int, int, int] | None:
    """``(top, left, bottom, right)`` (exclusive ends) of the non-zero part of ``template`` when its border is zero,
    so that a crop (:func:`crop_heatmaps`) is zero except for a copy of that box; None otherwise (a distance
    template, or a kernel that reaches the border)."""
    border = torch.cat([template[0], template[-1], template[:, 0], template[:, -1]])
    if (border != 0).any():
        return None
    rows, cols = torch.nonzero(template.any(dim=1)), torch.nonzero(template.any(dim=0))
    if rows.numel() == 0:
        return 0, 0, 0, 0
    return int(rows[0]), int(cols[0]), int(rows[-1]) + 1, int(cols[-1]) + 1


def paste_heatmaps(
    template: Tensor, box: tuple[int, int, int, int], xy: Tensor, height: int, width: int, like: Tensor | None = None
) -> Tensor:
    """:func:`crop_heatmaps` of a template that is zero outside ``box`` (:func:`support_box`), built by pasting
    that box into zero maps: the same values, without gathering every pixel of every map.

    ``like`` (optional, shaped like the result) gives the memory format of the maps (channels_last logits)."""
    lead, device = xy.shape[:-1], template.device
    pixel = _rounded_pixels("paste_heatmaps", xy, device).reshape(-1, 2)
    if like is not None and like.shape == (*lead, height, width):
        maps = torch.zeros_like(like, dtype=template.dtype, device=device, memory_format=torch.preserve_format)
    else:
        maps = template.new_zeros(*lead, height, width)
    top, left, bottom, right = box
    if bottom == top or right == left or maps.numel() == 0:
        return maps
    centre = template.shape[0] // 2
    rows = pixel[:, 1:2] - centre + torch.arange(top, bottom, device=device)  # (N, h): map rows of the box
    cols = pixel[:, 0:1] - centre + torch.arange(left, right, device=device)  # (N, w)
    inside = ((rows >= 0) & (rows < height))[:, :, None] & ((cols >= 0) & (cols < width))[:, None, :]
    point, box_row, box_col = torch.nonzero(inside, as_tuple=True)
    index = (*torch.unravel_index(point, lead), rows[point, box_row], cols[point, box_col])
    maps.index_put_(index, template[top:bottom, left:right][box_row, box_col])
    return maps
