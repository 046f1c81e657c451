"""peft_motion: motion style transfer for trajectory forecasters (MoSA, CoRL 2022) on Hugging Face PEFT.

Importing this package registers Y-Net and Y-Net-Mod with transformers' Auto classes and timm, and
MoSA (and the parallel-adapter baseline) as PEFT methods, so that ``get_peft_model`` and
``PeftModel.from_pretrained`` work with them. Import it before loading any MoSA adapter.
"""

__version__ = "0.1.0"

from . import zoo
from .adaptation import AdaptationSummary, load_official, prepare_for_adaptation
from .metrics import average_rounds, min_ade_k, min_fde_k, min_joint_ade_fde_k
from .models import (  # registers Y-Net, Y-Net-Mod and the ViT planner with the Auto classes and timm
    ViTPlanner,
    ViTPlannerConfig,
    ViTPlannerOutput,
    YNet,
    YNetConfig,
    YNetMod,
    YNetModConfig,
    YNetOutput,
    YNetPrediction,
)
from .training import ExperimentConfig, MotionTrainer, load_experiment_config, motion_training_arguments, run_benchmark
from .tuners import MoSAConfig, MoSAModel, ParallelConfig, ParallelModel  # registers the PEFT methods
from .tuners.mosa.selection import GroupSelection, select_groups
