"""Attention maps of the Level 5 ViT planner: the last block's attention from one token over the raster's patches.

`last_block_attention` runs the planner once with a forward pre-hook on the last timm ``Block.attn`` that keeps its
input tokens, and recomputes that layer's softmax attention ``softmax(q k^T * scale)`` from them with the layer's
own ``qkv`` (so adapters on q / v, such as MoSA's, are part of it), ``q_norm`` and ``k_norm``. The row of the
query token (the CLS token, or the patch under the ego's pixel) over the patch tokens, averaged over heads, is the
map (patch grid, rows sum to 1 with the prefix tokens). `plot_attention` overlays maps (e.g. before and after
adaptation) on the raster, boxes on top, with the ego's patch outlined: the paper's attention figure.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor


__all__ = ["ego_pixel", "last_block_attention", "plot_attention", "raster_rgb"]


def ego_pixel(raster_size: tuple[int, int] = (224, 224), ego_center: tuple[float, float] = (0.25, 0.5)) -> tuple:
    """(column, row) of the ego in the raster (l5kit ``RenderContext`` with ``set_origin_to_bottom=True``)."""
    width, height = raster_size
    return ego_center[0] * width, height - ego_center[1] * height


def _vit(planner):
    base = getattr(planner, "get_base_model", lambda: planner)()
    vit = getattr(base, "model", None)
    if vit is None or not hasattr(vit, "blocks") or not hasattr(vit, "patch_embed"):
        raise TypeError(f"{type(base).__name__}: not a ViT planner (no timm VisionTransformer at .model)")
    return vit


def last_block_attention(planner, image: Tensor, query: str | tuple[float, float] = "cls") -> Tensor:
    """(B, grid_h, grid_w) attention of the last block from ``query`` over the patches, averaged over heads.

    ``query`` is ``"cls"`` or an (x, y) raster pixel (e.g. `ego_pixel`), whose patch is the query token. The
    planner (a ``ViTPlanner`` or a PEFT model over one) runs in eval mode under ``no_grad``.
    """
    vit = _vit(planner)
    attention = vit.blocks[-1].attn
    grid_h, grid_w = vit.patch_embed.grid_size
    prefix = vit.num_prefix_tokens
    if query == "cls":
        if prefix < 1:
            raise ValueError("last_block_attention: this ViT has no CLS token; pass a pixel as query")
        token = 0
    else:
        patch_h, patch_w = vit.patch_embed.patch_size
        column, row = (int(v) for v in query)
        if not (0 <= row < grid_h * patch_h and 0 <= column < grid_w * patch_w):
            raise ValueError(f"last_block_attention: query pixel {query} is outside the {grid_w * patch_w} px raster")
        token = prefix + (row // patch_h) * grid_w + column // patch_w
    kept = {}
    handle = attention.register_forward_pre_hook(lambda module, args: kept.setdefault("x", args[0].detach()))
    was_training = planner.training
    planner.eval()
    try:
        with torch.no_grad():
            planner(image=image)
            x = kept["x"]
            batch, tokens, _ = x.shape
            qkv = attention.qkv(x).reshape(batch, tokens, 3, attention.num_heads, attention.head_dim)
            q, k = attention.q_norm(qkv[:, :, 0].transpose(1, 2)), attention.k_norm(qkv[:, :, 1].transpose(1, 2))
            weights = ((q[:, :, token : token + 1] * attention.scale) @ k.transpose(-2, -1)).softmax(dim=-1)
    finally:
        handle.remove()
        planner.train(was_training)
    return weights[:, :, 0, prefix:].mean(dim=1).reshape(batch, grid_h, grid_w).float()


AGENT_RGB, EGO_RGB = (0.1, 0.3, 1.0), (0.0, 0.8, 0.0)


def _box_channels(image: np.ndarray) -> int:
    return image.shape[0] - 3 if image.shape[0] % 2 else image.shape[0]  # an odd C has the 3 semantic channels


def raster_rgb(image: Tensor | np.ndarray) -> np.ndarray:
    """(H, W, 3) picture of an L5 (C, H, W) raster: the semantic RGB channels, or white where the raster has none
    or they are all zero (no map), with the current agents (blue) and ego (green) boxes drawn over them."""
    image = np.asarray(image, dtype=np.float32)
    boxes = _box_channels(image)
    semantic = image[boxes : boxes + 3]
    picture = semantic.transpose(1, 2, 0).copy() if semantic.any() else np.ones((*image.shape[1:], 3))
    picture[image[0] > 0.5] = AGENT_RGB
    picture[image[boxes // 2] > 0.5] = EGO_RGB
    return np.clip(picture, 0, 1)


def _boxes_layer(image: np.ndarray) -> np.ndarray:
    """(H, W, 4) RGBA: the current agent and ego boxes opaque, transparent elsewhere (drawn above the map)."""
    boxes = _box_channels(image)
    layer = np.zeros((*image.shape[1:], 4), dtype=np.float32)
    layer[image[0] > 0.5] = (*AGENT_RGB, 1.0)
    layer[image[boxes // 2] > 0.5] = (*EGO_RGB, 1.0)
    return layer


def plot_attention(image, maps: dict[str, Tensor | np.ndarray], ego_xy: tuple[float, float], patch: int = 16):
    """One panel per map: the raster, the map (upsampled to pixels, normalised to its maximum) over it, the agent
    and ego boxes on top and the ego's patch outlined."""
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    image = np.asarray(image, dtype=np.float32)
    picture, boxes = raster_rgb(image), _boxes_layer(image)
    figure, axes = plt.subplots(1, len(maps), figsize=(4 * len(maps), 4), squeeze=False)
    for axis, (label, attention) in zip(axes[0], maps.items()):
        attention = np.asarray(attention, dtype=np.float32)
        upsampled = np.kron(attention / max(attention.max(), 1e-12), np.ones((patch, patch)))
        axis.imshow(picture)
        axis.imshow(upsampled, cmap="magma", alpha=0.55, extent=(0, upsampled.shape[1], upsampled.shape[0], 0))
        axis.imshow(boxes)
        column, row = (int(v) // patch * patch for v in ego_xy)
        axis.add_patch(Rectangle((column, row), patch, patch, fill=False, edgecolor="lime", linewidth=2))
        axis.set_title(label)
        axis.set_axis_off()
    figure.tight_layout()
    return figure
