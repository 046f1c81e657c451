"""The model types an experiment config names (``model.type``): one :class:`~peft_motion.training.schema.registry.ModelEntry`
each, registered on import.

``ynet`` and ``ynet_mod`` are the goal-heatmap forecasters (presets of the authors' settings, their checkpoint
files loadable, MoSA groups by encoder stage or by Y-Net-Mod branch: S(cene), A(gent motion), F(usion) as in the
paper's tables); ``vit_planner`` is the Level 5 raster planner (no preset: ``model.overrides`` are its config).
"""

from peft_motion.models.vit_l5 import ViTPlanner, ViTPlannerConfig
from peft_motion.models.ynet import YNet, YNetConfig, YNetMod, YNetModConfig
from peft_motion.tasks import HEATMAP, PLANNER
from peft_motion.training.schema.registry import ModelEntry, register_model_type


__all__ = ["VIT_PLANNER", "YNET", "YNET_MOD", "YNET_MOD_GROUP_ALIASES"]

YNET_MOD_GROUP_ALIASES = {"S": "scene", "A": "agent", "F": "fusion"}
"""The paper's Y-Net-Mod tables name encoder groups by letter: S(cene), A(gent motion), F(usion)."""

YNET = register_model_type(
    ModelEntry("ynet", HEATMAP.name, YNetConfig, YNet, group_family="ynet", authors_checkpoint=True)
)
YNET_MOD = register_model_type(
    ModelEntry(
        "ynet_mod",
        HEATMAP.name,
        YNetModConfig,
        YNetMod,
        group_family="ynet_mod",
        group_aliases=YNET_MOD_GROUP_ALIASES,
        authors_checkpoint=True,
    )
)
VIT_PLANNER = register_model_type(
    ModelEntry(
        "vit_planner",
        PLANNER.name,
        ViTPlannerConfig,
        ViTPlanner,
        group_family="vit",
        presets=False,
        attention_maps=True,
    )
)
