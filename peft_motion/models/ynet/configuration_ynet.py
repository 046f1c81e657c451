"""Configurations of Y-Net (``model_type="ynet"``) and Y-Net-Mod (``"ynet_mod"``) and the authors' four presets.

The preset values are those of the MoSA code's ``config/{sdd,inD}_{short,long}term_*.yaml`` (TTST and CWS off,
20 goals), see ``reference-implementation.md`` section 1.1.
"""

from __future__ import annotations

from typing import Any, ClassVar

from transformers import PreTrainedConfig


YNET_PRESETS: dict[str, dict[str, Any]] = {
    "sdd_shortterm": {
        "resize_factor": 0.25,
        "obs_len": 8,
        "pred_len": 12,
        "waypoints": (11,),
        "temperature": 1.0,
        "rel_threshold": 0.01,
    },
    "sdd_longterm": {
        "resize_factor": 0.25,
        "obs_len": 5,
        "pred_len": 30,
        "waypoints": (14, 29),
        "temperature": 1.8,
        "rel_threshold": 0.002,
    },
    "ind_shortterm": {
        "resize_factor": 0.33,
        "obs_len": 8,
        "pred_len": 12,
        "waypoints": (11,),
        "temperature": 1.0,
        "rel_threshold": 0.002,
    },
    "ind_longterm": {
        "resize_factor": 0.33,
        "obs_len": 5,
        "pred_len": 30,
        "waypoints": (14, 29),
        "temperature": 1.8,
        "rel_threshold": 0.002,
    },
}


class YNetConfig(PreTrainedConfig):
    r"""Configuration of [`YNet`]; the defaults are the authors' SDD short-term setup (`from_preset("sdd_shortterm")`).

    Args:
        semantic_classes: channels of the semantic scene map (6 for the authors' segmentation networks).
        obs_len, pred_len: observed and predicted time steps.
        waypoints: future step indices the trajectory decoder is conditioned on; the last one is the goal.
        encoder_channels, decoder_channels: the 5 encoder / decoder widths (the encoder has 6 stages).
        resize_factor: original pixels -> model pixels.
        template_size: side of the heatmap templates; `None` means the authors' `int(4200 * resize_factor)`.
        kernel_length, kernel_sigma: the Gaussian of the training targets (31, 4).
        loss_scale: factor on both BCE losses (1000, because the targets are sum-normalised).
        temperature: goal maps are `sigmoid(logits / temperature)` at inference.
        num_goals: K_e, goals sampled per agent; num_trajectories: K_a, trajectories per goal (used with >1 waypoint).
        use_ttst, rel_threshold, ttst_num_samples, ttst_kmeans_tol, ttst_kmeans_iter_limit: Y-Net's test-time
            sampling trick (off in the MoSA experiments).
        use_cws, cws_sigma_factor, cws_ratio, cws_rot: Y-Net's conditional waypoint sampling (off in MoSA).
        predictor_bias_init: initial bias of both decoders' 1x1 predictors. `None` keeps torch's default (the
            authors'). Training from scratch then sits on a loss plateau near `2 * loss_scale * ln 2` until every
            logit has been pushed down; a prior such as `-log(H * W)` (the mean of the sum-normalised targets)
            starts below it. Only the initialisation changes: loaded checkpoints are unaffected.
    """

    model_type = "ynet"
    preset_names: ClassVar[tuple[str, ...]] = tuple(YNET_PRESETS)

    semantic_classes: int = 6
    obs_len: int = 8
    pred_len: int = 12
    waypoints: list[int] | tuple[int, ...] = (11,)
    encoder_channels: list[int] | tuple[int, ...] = (32, 32, 64, 64, 64)
    decoder_channels: list[int] | tuple[int, ...] = (64, 64, 64, 32, 32)
    resize_factor: float = 0.25
    template_size: int | None = None
    kernel_length: int = 31
    kernel_sigma: float = 4.0
    loss_scale: float = 1000.0
    temperature: float = 1.0
    num_goals: int = 20
    num_trajectories: int = 1
    use_ttst: bool = False
    rel_threshold: float = 0.01
    ttst_num_samples: int = 10000
    ttst_kmeans_tol: float = 1e-3
    ttst_kmeans_iter_limit: int = 1000
    use_cws: bool = False
    cws_sigma_factor: float = 6.0
    cws_ratio: float = 2.0
    cws_rot: bool = True
    predictor_bias_init: float | None = None

    def __post_init__(self, **kwargs):
        self.waypoints = [int(w) for w in self.waypoints]
        self.encoder_channels = [int(c) for c in self.encoder_channels]
        self.decoder_channels = [int(c) for c in self.decoder_channels]
        self._validate_architecture()
        super().__post_init__(**kwargs)

    def _validate_architecture(self) -> None:
        name = type(self).__name__
        if len(self.encoder_channels) != 5 or len(self.decoder_channels) != 5:
            raise ValueError(
                f"{name}: encoder_channels and decoder_channels must have 5 entries each, got "
                f"{self.encoder_channels} and {self.decoder_channels}"
            )
        if not self.waypoints or sorted(set(self.waypoints)) != self.waypoints:
            raise ValueError(f"{name}: waypoints must be a non-empty increasing list, got {self.waypoints}")
        if not 0 <= self.waypoints[0] or self.waypoints[-1] >= self.pred_len:
            raise ValueError(f"{name}: waypoints {self.waypoints} must lie in [0, pred_len={self.pred_len})")
        if min(self.obs_len, self.pred_len, self.semantic_classes, self.num_goals, self.num_trajectories) < 1:
            raise ValueError(
                f"{name}: obs_len, pred_len, semantic_classes, num_goals and num_trajectories must be >= 1"
            )

    @property
    def num_waypoints(self) -> int:
        return len(self.waypoints)

    @property
    def division_factor(self) -> int:
        """Scene height and width must be multiples of this (``2 ** len(encoder_channels)``)."""
        return 2 ** len(self.encoder_channels)

    @property
    def heatmap_template_size(self) -> int:
        return self.template_size if self.template_size is not None else int(4200 * self.resize_factor)

    @classmethod
    def from_preset(cls, name: str, **overrides) -> YNetConfig:
        """One of the authors' setups: `sdd_shortterm`, `sdd_longterm`, `ind_shortterm`, `ind_longterm`."""
        key = name.lower()
        if key not in YNET_PRESETS:
            raise ValueError(f"{cls.__name__}.from_preset: unknown preset {name!r}; valid: {sorted(YNET_PRESETS)}")
        return cls(**{**YNET_PRESETS[key], **overrides})


class YNetModConfig(YNetConfig):
    r"""Configuration of [`YNetMod`]: Y-Net with separate scene and agent-motion encoder branches fused later.

    Args:
        n_fusion: number of conv stages after the fusion point (the authors use 2: fusion after H/4).
        All other arguments as in [`YNetConfig`]; all encoder channels must be even (each branch gets half).
    """

    model_type = "ynet_mod"

    n_fusion: int = 2

    def _validate_architecture(self) -> None:
        super()._validate_architecture()
        if any(c % 2 for c in self.encoder_channels):
            raise ValueError(f"YNetModConfig: encoder_channels must all be even, got {self.encoder_channels}")
        if not 1 <= self.n_fusion <= len(self.encoder_channels) - 1:
            raise ValueError(
                f"YNetModConfig: n_fusion must be in [1, {len(self.encoder_channels) - 1}], got {self.n_fusion}"
            )
