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
    if xy.shape[-1:] != (2,):
        raise ValueError(f"crop_heatmaps: xy must have shape (..., 2), got {tuple(xy.shape)}")
    if not torch.isfinite(xy).all():
        raise ValueError("crop_heatmaps: xy contains NaN or inf coordinates")
    size = template.shape[0]
    centre = size // 2
    pixel = torch.round(xy.detach().to(device=template.device, dtype=torch.float64)).long()
    rows = centre - pixel[..., 1:2] + torch.arange(height, device=template.device)  # (..., H)
    cols = centre - pixel[..., 0:1] + torch.arange(width, device=template.device)  # (..., W)
    rows = rows.clamp_(0, size - 1)
    cols = cols.clamp_(0, size - 1)
    return template[rows[..., :, None], cols[..., None, :]]
