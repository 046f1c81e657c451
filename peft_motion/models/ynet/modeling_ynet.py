"""Y-Net and Y-Net-Mod as transformers ``PreTrainedModel`` s: encoders, the U-Net decoder, loss and inference.

Module and parameter names are the authors' (``encoder.stages.0.0.weight``, ``goal_decoder.center.0.weight``,
``encoder.scene_stages...`` for Y-Net-Mod), so their checkpoints load with ``strict=True`` once the segmentation
network's keys are dropped (see :mod:`peft_motion.models.ynet.official`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from transformers import PreTrainedModel
from transformers import initialization as init
from transformers.utils import ModelOutput

from ...precision import autocast
from .configuration_ynet import YNetConfig, YNetModConfig
from .fused import (
    bce_with_logits,
    broadcast_cat,
    compute_dtype,
    conv_cat_relu,
    conv_relu,
    has_hooks,
    is_channels_last,
    run_layers,
    upsample_conv,
)
from .heatmaps import crop_heatmaps, distance_template, gaussian_template, paste_heatmaps, support_box
from .sampling import sample_waypoints, softargmax


def _conv3x3(in_channels: int, out_channels: int) -> nn.Conv2d:
    return nn.Conv2d(in_channels, out_channels, kernel_size=3, stride=1, padding=1)


def _first_stage(in_channels: int, out_channels: int) -> nn.Sequential:
    return nn.Sequential(_conv3x3(in_channels, out_channels), nn.ReLU())


def _down_stage(in_channels: int, out_channels: int) -> nn.Sequential:
    """MaxPool, then two conv+ReLU (indices 0 pool, 1 conv, 2 relu, 3 conv, 4 relu as in the authors' code)."""
    return nn.Sequential(
        nn.MaxPool2d(kernel_size=2, stride=2),
        _conv3x3(in_channels, out_channels),
        nn.ReLU(),
        _conv3x3(out_channels, out_channels),
        nn.ReLU(),
    )


def _pool_stage() -> nn.Sequential:
    return nn.Sequential(nn.MaxPool2d(kernel_size=2, stride=2))


class YNetEncoder(nn.Module):
    """Y-Net encoder: 6 stages (one conv, four pool+2 conv, a final pool); returns all 6 feature maps."""

    def __init__(self, in_channels: int, channels: list[int]):
        super().__init__()
        self.stages = nn.ModuleList(
            [_first_stage(in_channels, channels[0])]
            + [_down_stage(channels[i], channels[i + 1]) for i in range(len(channels) - 1)]
            + [_pool_stage()]
        )

    def forward(self, x: Tensor) -> list[Tensor]:
        features = []
        for stage in self.stages:
            x = run_layers(stage, x)
            features.append(x)
        return features


class YNetModEncoder(nn.Module):
    """Y-Net-Mod encoder: separate scene and motion branches (half width each), concatenated per level as
    ``[scene, motion]``, then shared fusion stages; the 6 outputs have the same shapes as :class:`YNetEncoder`'s."""

    def __init__(self, scene_channels: int, motion_channels: int, channels: list[int], n_fusion: int):
        super().__init__()
        half = [c // 2 for c in channels]
        n_separate = len(channels) - n_fusion - 1
        self.scene_stages = self._branch(scene_channels, half, n_separate)
        self.motion_stages = self._branch(motion_channels, half, n_separate)
        self.fusion_stages = nn.ModuleList(
            [_down_stage(channels[i], channels[i + 1]) for i in range(n_separate, len(channels) - 1)] + [_pool_stage()]
        )

    @staticmethod
    def _branch(in_channels: int, half: list[int], n_separate: int) -> nn.ModuleList:
        return nn.ModuleList(
            [_first_stage(in_channels, half[0])]
            + [_down_stage(half[i - 1], half[i]) for i in range(1, n_separate + 1)]
        )

    def forward(self, scene: Tensor, motion: Tensor) -> list[Tensor]:
        features = []
        layout = torch.channels_last if is_channels_last(motion) else torch.contiguous_format
        for scene_stage, motion_stage in zip(self.scene_stages, self.motion_stages):
            scene, motion = run_layers(scene_stage, scene), run_layers(motion_stage, motion)
            features.append(broadcast_cat([scene, motion], layout))
        x = features[-1]
        for stage in self.fusion_stages:
            x = run_layers(stage, x)
            features.append(x)
        return features


class YNetDecoder(nn.Module):
    """U-Net decoder from H/32 up to H: per-step logits ``(B, output_len, H, W)``.

    ``extra_channels`` is added to every skip feature (the waypoint maps of the trajectory decoder).
    """

    def __init__(self, encoder_channels: list[int], decoder_channels: list[int], output_len: int, extra_channels=0):
        super().__init__()
        skip_channels = [c + extra_channels for c in encoder_channels][::-1]
        center_channels = skip_channels[0]
        self.center = nn.Sequential(
            _conv3x3(center_channels, 2 * center_channels),
            nn.ReLU(),
            _conv3x3(2 * center_channels, 2 * center_channels),
            nn.ReLU(),
        )
        upsample_in = [2 * center_channels] + list(decoder_channels[:-1])
        upsample_out = [c // 2 for c in upsample_in]
        self.upsample_conv = nn.ModuleList(_conv3x3(c_in, c_out) for c_in, c_out in zip(upsample_in, upsample_out))
        self.decoder = nn.ModuleList(
            nn.Sequential(_conv3x3(skip + up, out), nn.ReLU(), _conv3x3(out, out), nn.ReLU())
            for skip, up, out in zip(skip_channels, upsample_out, decoder_channels)
        )
        self.predictor = nn.Conv2d(decoder_channels[-1], output_len, kernel_size=1, stride=1, padding=0)

    def forward(self, features: list[Tensor], extras: list[Tensor] | None = None) -> Tensor:
        """Logits from the encoder ``features`` (finest first); ``extras`` (the same levels), when given, are
        appended to each skip feature, which is the same as passing ``[cat(f, e) for f, e in zip(features, extras)]``
        without the copy of every feature map that those concatenations make."""
        features = features[::-1]
        extras = [()] * len(features) if extras is None else [(extra,) for extra in extras[::-1]]
        x = run_layers(self.center, torch.cat([features[0], *extras[0]], dim=1) if extras[0] else features[0])
        for skip, extra, block, upsample in zip(features[1:], extras[1:], self.decoder, self.upsample_conv):
            parts = [upsample_conv(upsample, x), skip, *extra]
            if torch.is_grad_enabled() and self._starts_with_conv_relu(block):  # training; predict keeps its path
                x = run_layers(block[2:], conv_cat_relu(block[0], parts))
            else:
                x = run_layers(block, torch.cat(parts, dim=1))
        return self.predictor(x)

    @staticmethod
    def _starts_with_conv_relu(block: nn.Sequential) -> bool:
        """Whether ``block`` is conv, ReLU, ... with no hooks, so that :func:`conv_cat_relu` may run its first two."""
        return len(block) > 2 and type(block[1]) is nn.ReLU and not any(has_hooks(m) for m in (block, *block))

    def _first_convs(self) -> list[nn.Module]:
        return [self.center[0]] + [block[0] for block in self.decoder]

    def skip_cache(self, features: list[Tensor]) -> list[Tensor] | None:
        """The part of each level's first conv that sees only the encoder features (bias included), for decoding many
        waypoint sets over the same features; ``None`` when a first conv is not a plain ``nn.Conv2d`` (an adapter
        wraps it) or has forward hooks, where :meth:`forward` must be used."""
        convs = self._first_convs()
        if any(type(conv) is not nn.Conv2d or has_hooks(conv) for conv in convs):
            return None
        features = features[::-1]
        offsets = [0] + [upsample.out_channels for upsample in self.upsample_conv]
        return [
            conv._conv_forward(feature, conv.weight[:, offset : offset + feature.shape[1]], conv.bias)
            for conv, feature, offset in zip(convs, features, offsets)
        ]

    def forward_cached(self, features: list[Tensor], cache: list[Tensor], maps: list[Tensor]) -> Tensor:
        """:meth:`forward` on ``[cat(f, m) for f, m in zip(features, maps)]`` with the features' part taken from
        :meth:`skip_cache`: the same logits up to float rounding, without convolving the features again.

        Each level's first conv sees ``cat(upsampled, maps)`` (the features' columns of its kernel are in the cache)
        and adds the cache and its ReLU as post-ops (:func:`~.fused.conv_relu`): at a whole-scene canvas those
        map-sized passes, not the convolutions, were most of a decode."""
        features, maps = features[::-1], maps[::-1]
        convs = self._first_convs()
        centre = convs[0]
        x = conv_relu(centre, maps[0], centre.weight[:, features[0].shape[1] :], None, add=cache[0])
        x = run_layers(self.center[2:], x)
        for level, (block, upsample) in enumerate(zip(self.decoder, self.upsample_conv), start=1):
            up = upsample_conv(upsample, x)
            conv, split = convs[level], up.shape[1] + features[level].shape[1]
            weight = torch.cat([conv.weight[:, : up.shape[1]], conv.weight[:, split:]], dim=1)
            x = conv_relu(conv, torch.cat([up, maps[level]], dim=1), weight, None, add=cache[level])
            x = run_layers(block[2:], x)
        return self.predictor(x)


@dataclass
class YNetOutput(ModelOutput):
    """``loss`` (with ``future``), goal-decoder logits and, with ``future``, teacher-forced trajectory logits;
    both logits are ``(B, pred_len, H, W)``."""

    loss: Tensor | None = None
    goal_logits: Tensor | None = None
    traj_logits: Tensor | None = None


@dataclass
class YNetPrediction(ModelOutput):
    """Sampled futures in model pixels: ``trajectories (B, K, pred_len, 2)``, the sampled goals ``(B, K, 2)`` (the
    authors' FDE uses them), all sampled waypoints ``(B, K, n_waypoints, 2)`` and the goal logits."""

    trajectories: Tensor | None = None
    goals: Tensor | None = None
    waypoints: Tensor | None = None
    goal_logits: Tensor | None = None


def waypoint_pyramid(
    maps: Tensor, num_levels: int, memory_format: torch.memory_format = torch.contiguous_format
) -> list[Tensor]:
    """``maps`` avg-pooled by ``2**i`` for ``i = 0..num_levels-1`` (the trajectory decoder's conditioning), each
    level then converted to ``memory_format``. Pooled in ``maps``' own layout (NCHW from :meth:`distance_maps`):
    over channels_last strides torch's kernel vectorises over the channels, which these one-per-waypoint maps do
    not fill (17 against 5 ms for one waypoint at 10x416x512)."""
    levels = [maps] + [F.avg_pool2d(maps, kernel_size=2**i, stride=2**i) for i in range(1, num_levels)]
    return [level.to(memory_format=memory_format) for level in levels]


def _conv_inputs(*inputs: Tensor) -> list[Tensor]:
    """``inputs`` in the dtype their first convolutions compute in (bf16 under a bf16 autocast), cast before the
    layout copy: a dense cast, then a copy of the smaller dtype, instead of the fp32 copy and autocast's cast."""
    return [x.to(compute_dtype(x)) for x in inputs]


def _tuner_layers(model: nn.Module) -> list[tuple[str, nn.Module]]:
    """``(name, module)`` of the PEFT tuner layers injected into ``model`` (outermost only)."""
    from peft.tuners.tuners_utils import BaseTunerLayer

    found = []
    for name, module in model.named_modules():
        if isinstance(module, BaseTunerLayer) and not any(name.startswith(f"{outer}.") for outer, _ in found):
            found.append((name, module))
    return found


class YNetPreTrainedModel(PreTrainedModel):
    """Shared loss and inference of Y-Net and Y-Net-Mod; subclasses build ``encoder`` and define :meth:`encode`."""

    config_class = YNetConfig
    base_model_prefix = "ynet"
    main_input_name = "scene"
    input_modalities = "image"
    accepts_loss_kwargs = False
    supports_gradient_checkpointing = False

    def __init__(self, config: YNetConfig):
        super().__init__(config)
        self._templates: dict[tuple, tuple[Tensor, tuple[int, int, int, int] | None]] = {}
        self.encoder = self._build_encoder(config)
        self.goal_decoder = YNetDecoder(config.encoder_channels, config.decoder_channels, config.pred_len)
        self.traj_decoder = YNetDecoder(
            config.encoder_channels, config.decoder_channels, config.pred_len, extra_channels=config.num_waypoints
        )
        self.post_init()

    def _build_encoder(self, config: YNetConfig) -> nn.Module:
        raise NotImplementedError

    def encode(self, scene: Tensor, observed_maps: Tensor) -> list[Tensor]:
        """The 6 encoder feature maps for a semantic ``scene`` and the observed distance maps."""
        raise NotImplementedError

    def save_pretrained(self, save_directory, *args, **kwargs):
        """``PreTrainedModel.save_pretrained``; on a Y-Net that PEFT has wrapped (its layers carry adapters), the
        **base** weights are saved in the base key layout, without the adapters, and a warning says so.

        (``get_peft_model`` changes the model in place: saving it the plain way would write keys such as
        ``encoder.stages.0.0.base_layer.weight`` that reload as random weights.) Merged adapters are refused: the
        base weights then hold the adapters' deltas; ``merge_and_unload()`` first, or unmerge.
        """
        tuner_layers = _tuner_layers(self)
        if not tuner_layers:
            return super().save_pretrained(save_directory, *args, **kwargs)
        if any(getattr(layer, "merged", False) for _, layer in tuner_layers):
            raise ValueError(
                f"{type(self).__name__}.save_pretrained: adapters are merged into this model's weights; call "
                "peft_model.merge_and_unload() and save its result, or unmerge() to save the base"
            )
        import copy

        from peft_motion.output import warn

        warn(
            f"{type(self).__name__}.save_pretrained: this model is wrapped by PEFT; saving its base weights without "
            "the adapters (save those with peft_model.save_pretrained(folder))"
        )
        base = copy.deepcopy(self)
        for name, layer in _tuner_layers(base):
            parent_name, _, child = name.rpartition(".")
            setattr(base.get_submodule(parent_name) if parent_name else base, child, layer.get_base_layer())
        return base.save_pretrained(save_directory, *args, **kwargs)

    @property
    def memory_format(self) -> torch.memory_format:
        """``torch.channels_last`` after ``model.to(memory_format=torch.channels_last)``, else ``contiguous_format``.

        Inputs are brought to this format inside the model (an expanded scene concatenated with the observed maps,
        or one-channel waypoint maps, would otherwise fall back to NCHW), so every conv runs in the weights' layout:
        on CPU (oneDNN) channels_last makes training steps ~25% and ``predict`` ~15% faster.
        """
        weight = next(p for p in self.encoder.parameters() if p.ndim == 4)
        return torch.channels_last if is_channels_last(weight) else torch.contiguous_format

    def _init_weights(self, module):
        # torch's own Conv2d default (kaiming-uniform a=sqrt(5), uniform bias), instead of v5's N(0, 0.02)
        if isinstance(module, nn.Conv2d):
            init.kaiming_uniform_(module.weight, a=math.sqrt(5))
            if module.bias is not None:
                if self.config.predictor_bias_init is not None and module in self._predictors():
                    init.constant_(module.bias, self.config.predictor_bias_init)
                else:
                    bound = 1 / math.sqrt(module.weight[0].numel())
                    init.uniform_(module.bias, -bound, bound)

    def _predictors(self) -> tuple[nn.Module, ...]:
        return tuple(getattr(self, name).predictor for name in ("goal_decoder", "traj_decoder") if hasattr(self, name))

    # ---- heatmaps --------------------------------------------------------------------------------------------

    def _template(self, kind: str, like: Tensor) -> tuple[Tensor, tuple[int, int, int, int] | None]:
        """The ``kind`` template on ``like``'s device and dtype, with its :func:`.heatmaps.support_box`."""
        cfg = self.config
        size = cfg.heatmap_template_size
        key = (kind, size, cfg.kernel_length, cfg.kernel_sigma, like.device, like.dtype)
        if key not in self._templates:
            template = (
                distance_template(size)
                if kind == "distance"
                else gaussian_template(size, cfg.kernel_length, cfg.kernel_sigma)
            )
            template = template.to(device=like.device, dtype=like.dtype)
            self._templates[key] = template, support_box(template)
        return self._templates[key]

    def distance_maps(self, xy: Tensor, like: Tensor) -> Tensor:
        """Distance maps ``(..., H, W)`` of positions ``xy (..., 2)`` on the grid of ``like (B, C, H, W)``."""
        return crop_heatmaps(self._template("distance", like)[0], xy, like.shape[-2], like.shape[-1])

    def gaussian_maps(self, xy: Tensor, like: Tensor) -> Tensor:
        """Sum-normalised Gaussian targets ``(..., H, W)`` of positions ``xy (..., 2)``, in the memory format of
        ``like`` when it has their shape; the kernels are pasted into zero maps (:func:`.heatmaps.paste_heatmaps`)."""
        template, box = self._template("gaussian", like)
        if box is None:
            return crop_heatmaps(template, xy, like.shape[-2], like.shape[-1])
        return paste_heatmaps(template, box, xy, like.shape[-2], like.shape[-1], like=like)

    # ---- checks ----------------------------------------------------------------------------------------------

    def _check_maps(self, scene: Tensor, observed_maps: Tensor) -> None:
        cfg, name = self.config, type(self).__name__
        for field, tensor, channels in (
            ("scene", scene, cfg.semantic_classes),
            ("observed_maps", observed_maps, cfg.obs_len),
        ):
            if tensor.ndim != 4:
                raise ValueError(f"{name}: {field} must be (B, C, H, W), got shape {tuple(tensor.shape)}")
            if tensor.shape[1] != channels:
                what = "semantic_classes" if field == "scene" else "obs_len"
                raise ValueError(
                    f"{name}: {field} has {tensor.shape[1]} channels, expected {what}={channels} "
                    f"(shape {tuple(tensor.shape)})"
                )
        height, width = scene.shape[-2:]
        if height % cfg.division_factor or width % cfg.division_factor:
            raise ValueError(
                f"{name}: scene height and width must be multiples of {cfg.division_factor}, got {height}x{width} "
                "(pad bottom/right as the authors do)"
            )
        if observed_maps.shape[-2:] != scene.shape[-2:]:
            raise ValueError(
                f"{name}: observed_maps are {tuple(observed_maps.shape[-2:])} but scene is {(height, width)}"
            )
        if scene.shape[0] not in (1, observed_maps.shape[0]):
            raise ValueError(
                f"{name}: scene batch {scene.shape[0]} must be 1 or match observed_maps batch {observed_maps.shape[0]}"
            )

    def _check_coordinates(self, field: str, xy: Tensor, batch: int, steps: int) -> None:
        name = type(self).__name__
        if xy.shape != (batch, steps, 2):
            raise ValueError(f"{name}: {field} must have shape {(batch, steps, 2)}, got {tuple(xy.shape)}")
        if not torch.isfinite(xy).all():
            raise ValueError(f"{name}: {field} contains NaN or inf coordinates")

    # ---- forward / inference ---------------------------------------------------------------------------------

    def decode_trajectories(
        self, features: list[Tensor], waypoints_xy: Tensor, cache: list[Tensor] | None = None
    ) -> Tensor:
        """Trajectory-decoder logits ``(B, pred_len, H, W)`` conditioned on waypoints ``(B, n_waypoints, 2)``;
        ``cache`` (``traj_decoder.skip_cache(features)``) skips re-convolving the features for each waypoint set."""
        pyramid = waypoint_pyramid(self.distance_maps(waypoints_xy, features[0]), len(features), self.memory_format)
        if cache is not None:
            return self.traj_decoder.forward_cached(features, cache, pyramid)
        return self.traj_decoder(features, pyramid)

    def forward(self, scene: Tensor, observed_maps: Tensor, future: Tensor | None = None) -> YNetOutput:
        """Goal logits; with ``future (B, pred_len, 2)`` also the teacher-forced trajectory logits and the loss
        (BCE-with-logits of both decoders against the Gaussian targets, times ``loss_scale``).

        Under a bf16 autocast the convolutions run in bfloat16; the targets and the loss are computed in float32."""
        self._check_maps(scene, observed_maps)
        features = self.encode(scene, observed_maps)
        goal_logits = self.goal_decoder(features)
        if future is None:
            return YNetOutput(goal_logits=goal_logits)
        self._check_coordinates("future", future, observed_maps.shape[0], self.config.pred_len)
        traj_logits = self.decode_trajectories(features, future[:, self.config.waypoints])
        goal_logits, traj_logits = goal_logits.float(), traj_logits.float()
        targets = self.gaussian_maps(future, goal_logits)
        loss = (bce_with_logits(goal_logits, targets) + bce_with_logits(traj_logits, targets)) * self.config.loss_scale
        return YNetOutput(loss=loss, goal_logits=goal_logits, traj_logits=traj_logits)

    @torch.no_grad()
    def predict(
        self,
        scene: Tensor,
        observed_maps: Tensor,
        observed: Tensor | None = None,
        num_goals: int | None = None,
        generator: torch.Generator | None = None,
        precision: str | None = None,
        with_trajectories: bool = True,
    ) -> YNetPrediction:
        """Sample ``num_goals`` (default ``config.num_goals``) goals and decode one trajectory per waypoint sample.

        ``precision`` ``"bf16"`` (or ``"auto"``, see :mod:`peft_motion.precision`) runs the encoder and decoders
        under a bfloat16 autocast; the goal probabilities, sampling, k-means and softargmax stay float32.
        ``observed (B, obs_len, 2)`` is needed only with ``config.use_cws`` (it uses the last observed position).
        K is ``num_goals`` with one waypoint, ``num_goals * config.num_trajectories`` with more (the authors' rule).
        ``with_trajectories=False`` stops after the sampling (``trajectories`` is None): the top-K FDE needs only the
        goals, and the K trajectory decodes are most of a forecast's cost.
        """
        return self.predict_rounds(
            scene, observed_maps, [generator], observed, num_goals, precision, with_trajectories
        )[0]

    @torch.no_grad()
    def predict_rounds(
        self,
        scene: Tensor,
        observed_maps: Tensor,
        generators: list[torch.Generator | None],
        observed: Tensor | None = None,
        num_goals: int | None = None,
        precision: str | None = None,
        with_trajectories: bool = True,
    ) -> list[YNetPrediction]:
        """:meth:`predict` once per generator (the authors' test rounds), each round drawing from its own generator;
        what does not depend on the draw (the encoder features, the goal logits, the trajectory decoder's skip
        cache) is computed once for all rounds. Round ``r`` equals ``predict(..., generator=generators[r])``."""
        cfg = self.config
        num_goals = cfg.num_goals if num_goals is None else num_goals
        if isinstance(num_goals, bool) or not isinstance(num_goals, int) or num_goals < 1:
            raise ValueError(f"{type(self).__name__}.predict: num_goals must be an integer >= 1, got {num_goals!r}")
        if len(generators) < 1:
            raise ValueError(f"{type(self).__name__}.predict_rounds: generators must hold at least one round")
        self._check_maps(scene, observed_maps)
        batch = observed_maps.shape[0]
        last_observed = None
        if observed is not None:
            self._check_coordinates("observed", observed, batch, cfg.obs_len)
            last_observed = observed[:, -1]
        if cfg.use_cws and cfg.num_waypoints > 1 and last_observed is None:
            raise ValueError(f"{type(self).__name__}.predict: config.use_cws needs `observed` (B, obs_len, 2)")
        device_type = scene.device.type
        with autocast(precision, device_type):
            features = self.encode(scene, observed_maps)
            goal_logits = self.goal_decoder(features).float()
            cache = self.traj_decoder.skip_cache(features) if with_trajectories else None
        predictions = []
        for generator in generators:
            waypoints = sample_waypoints(
                goal_logits[:, cfg.waypoints], cfg, num_goals, last_observed, generator
            )  # (B, K, n_wp, 2)
            prediction = YNetPrediction(goals=waypoints[:, :, -1], waypoints=waypoints, goal_logits=goal_logits)
            if with_trajectories:
                decoded = []
                for k in range(waypoints.shape[1]):
                    with autocast(precision, device_type):
                        logits = self.decode_trajectories(features, waypoints[:, k], cache)
                    decoded.append(softargmax(logits))
                prediction.trajectories = torch.stack(decoded, dim=1)
            predictions.append(prediction)
        return predictions

    @classmethod
    def from_pretrained(cls, pretrained_model_name_or_path, *args, **kwargs):
        """``PreTrainedModel.from_pretrained``; it also takes a model-zoo entry name (``"ynet_sdd_trajnet"``, when no
        local folder has that name), and a local-looking path that does not exist is a ``FileNotFoundError`` naming
        it and listing the zoo (see :func:`peft_motion.zoo.resolve`)."""
        from peft_motion.zoo import resolve

        return super().from_pretrained(resolve(pretrained_model_name_or_path), *args, **kwargs)

    @classmethod
    def from_official_checkpoint(
        cls,
        path_or_state_dict,
        config: YNetConfig | None = None,
        allow_pickle: bool = False,
        preset: str | None = None,
    ):
        """Build the model from a checkpoint saved by the authors' code (a path, a state dict or a module).

        The architecture is read from the tensor shapes; ``preset`` (or a full ``config``) supplies the dataset
        fields such as ``resize_factor``. A pickled whole module is only unpickled with ``allow_pickle=True``.
        See :mod:`peft_motion.models.ynet.official`.
        """
        from .official import load_official_checkpoint

        by_kind = {False: YNet, True: YNetMod} if cls is YNetPreTrainedModel else None  # the base picks by the keys
        return load_official_checkpoint(
            cls, path_or_state_dict, config=config, allow_pickle=allow_pickle, preset=preset, by_kind=by_kind
        )


class YNet(YNetPreTrainedModel):
    """Y-Net (Mangalam et al., ICCV 2021) as used by MoSA: one encoder over ``[scene, observed_maps]``."""

    config_class = YNetConfig

    def _build_encoder(self, config: YNetConfig) -> nn.Module:
        return YNetEncoder(config.semantic_classes + config.obs_len, config.encoder_channels)

    def encode(self, scene: Tensor, observed_maps: Tensor) -> list[Tensor]:
        """The encoder over ``[scene, observed_maps]``, written once in the model's layout (:func:`_conv_inputs`)."""
        return self.encoder(broadcast_cat(_conv_inputs(scene, observed_maps), self.memory_format))


class YNetMod(YNetPreTrainedModel):
    """Y-Net-Mod (MoSA's modular Y-Net): separate scene and agent-motion encoders fused after H/4."""

    config_class = YNetModConfig

    def _build_encoder(self, config: YNetModConfig) -> nn.Module:
        if not isinstance(config, YNetModConfig):
            raise TypeError(f"YNetMod needs a YNetModConfig, got {type(config).__name__}")
        return YNetModEncoder(config.semantic_classes, config.obs_len, config.encoder_channels, config.n_fusion)

    def encode(self, scene: Tensor, observed_maps: Tensor) -> list[Tensor]:
        """The two branches over ``scene`` and ``observed_maps`` in the model's layout (:func:`_conv_inputs`)."""
        layout = self.memory_format
        return self.encoder(*(x.to(memory_format=layout) for x in _conv_inputs(scene, observed_maps)))
