"""The Lyft Level 5 raster planner of the MoSA L5 experiments: timm's ViT-Tiny with a trajectory head, and its loss.

Faithful to ``l5kit/planning/rasterized/xmer.py::TransformerModel`` of vita-epfl/motion-style-transfer-l5kit:
``vit_tiny_patch16_224`` with ``in_chans`` raster channels (5 = 3 semantic + 2 box channels for
``history_num_frames=0``) and ``head = Linear(192, 3 * future_num_frames)`` predicting ``(x, y, yaw)`` per step;
the loss is ``mean(MSE(outputs, targets, reduction="none") * availabilities * weights_scaling)``. The submodule
is named ``model`` and the buffer ``weights_scaling``, as in the authors' checkpoint
(``vit_tiny_split_73140_steps.pth``), so it loads with ``strict=True``. Weights start random (no network access).
"""

from __future__ import annotations

from dataclasses import dataclass

import timm
import torch
import torch.nn.functional as F
from torch import Tensor
from transformers import AutoConfig, AutoModel, PreTrainedConfig, PreTrainedModel
from transformers.utils import ModelOutput


class ViTPlannerConfig(PreTrainedConfig):
    r"""Configuration of [`ViTPlanner`].

    Args:
        backbone: timm ViT architecture (the authors' `vit_tiny` is `vit_tiny_patch16_224`).
        in_channels: raster channels (5 for `py_semantic` with `history_num_frames=0`).
        image_size: raster side in pixels (224).
        future_num_frames: predicted steps (12 at 10 Hz).
        weights_scaling: loss weights of (x, y, yaw).
        dropout: `drop_rate` and `drop_path_rate` of the backbone (0 in the authors' configs).
    """

    model_type = "vit_l5_planner"

    backbone: str = "vit_tiny_patch16_224"
    in_channels: int = 5
    image_size: int = 224
    future_num_frames: int = 12
    weights_scaling: list[float] | tuple[float, ...] = (1.0, 1.0, 1.0)
    dropout: float = 0.0

    def __post_init__(self, **kwargs):
        self.weights_scaling = [float(w) for w in self.weights_scaling]
        if len(self.weights_scaling) != 3:
            raise ValueError(
                f"ViTPlannerConfig: weights_scaling needs 3 values (x, y, yaw), got {self.weights_scaling}"
            )
        super().__post_init__(**kwargs)


@dataclass
class ViTPlannerOutput(ModelOutput):
    """``positions (B, T, 2)`` and ``yaws (B, T, 1)`` in the ego frame; ``loss`` when targets are given."""

    loss: Tensor | None = None
    positions: Tensor | None = None
    yaws: Tensor | None = None


class ViTPlanner(PreTrainedModel):
    """ViT-Tiny raster planner: ``image (B, C, 224, 224)`` -> ``(x, y, yaw)`` for ``future_num_frames`` steps."""

    config_class = ViTPlannerConfig
    base_model_prefix = "planner"
    main_input_name = "image"
    input_modalities = "image"
    accepts_loss_kwargs = False

    def __init__(self, config: ViTPlannerConfig):
        super().__init__(config)
        self.model = timm.create_model(
            config.backbone,
            pretrained=False,
            in_chans=config.in_channels,
            num_classes=3 * config.future_num_frames,
            img_size=config.image_size,
            drop_rate=config.dropout,
            drop_path_rate=config.dropout,
        )
        self.register_buffer("weights_scaling", torch.tensor(config.weights_scaling))
        self.post_init()

    def _init_weights(self, module):
        # keep timm's own ViT initialisation (transformers' default would redraw every Linear from N(0, 0.02))
        pass

    def forward(
        self,
        image: Tensor,
        target_positions: Tensor | None = None,
        target_yaws: Tensor | None = None,
        target_availabilities: Tensor | None = None,
    ) -> ViTPlannerOutput:
        cfg = self.config
        expected = (cfg.in_channels, cfg.image_size, cfg.image_size)
        if image.ndim != 4 or tuple(image.shape[1:]) != expected:
            raise ValueError(
                f"ViTPlanner: image must be (B, {', '.join(map(str, expected))}), got {tuple(image.shape)}"
            )
        batch, steps = image.shape[0], cfg.future_num_frames
        predicted = self.model(image).view(batch, steps, 3).float()  # float32 loss under a bf16 autocast
        loss = None
        targets = (target_positions, target_yaws, target_availabilities)
        if any(t is not None for t in targets):
            if any(t is None for t in targets):
                raise ValueError("ViTPlanner: the loss needs target_positions, target_yaws and target_availabilities")
            for name, tensor, shape in zip(
                ("target_positions", "target_yaws", "target_availabilities"),
                targets,
                ((batch, steps, 2), (batch, steps, 1), (batch, steps)),
            ):
                if tuple(tensor.shape) != shape:
                    raise ValueError(f"ViTPlanner: {name} must have shape {shape}, got {tuple(tensor.shape)}")
            target = torch.cat([target_positions, target_yaws], dim=-1)
            weights = target_availabilities[..., None] * self.weights_scaling
            loss = (F.mse_loss(predicted, target, reduction="none") * weights).mean()
        return ViTPlannerOutput(loss=loss, positions=predicted[..., :2], yaws=predicted[..., 2:3])

    @classmethod
    def from_official_checkpoint(cls, path, config: ViTPlannerConfig | None = None) -> ViTPlanner:
        """Load the authors' ``TransformerModel`` state dict (keys ``model.*`` and ``weights_scaling``) safely."""
        state_dict = torch.load(path, map_location="cpu", weights_only=True)
        state_dict = state_dict.get("state_dict", state_dict)
        state_dict = {k.removeprefix("module."): v for k, v in state_dict.items()}
        if config is None:
            head = state_dict.get("model.head.weight")
            proj = state_dict.get("model.patch_embed.proj.weight")
            if head is None or proj is None:
                raise ValueError(f"{path!s}: no model.head.weight / model.patch_embed.proj.weight; not a ViT planner")
            config = ViTPlannerConfig(in_channels=proj.shape[1], future_num_frames=head.shape[0] // 3)
        model = cls(config)
        try:
            model.load_state_dict(state_dict, strict=True)
        except RuntimeError as error:
            raise ValueError(
                f"{path!s} does not match {config.backbone} with {config.in_channels} channels and "
                f"{config.future_num_frames} steps: {error}"
            ) from error
        return model.eval()


AutoConfig.register(ViTPlannerConfig.model_type, ViTPlannerConfig, exist_ok=True)
AutoModel.register(ViTPlannerConfig, ViTPlanner, exist_ok=True)
