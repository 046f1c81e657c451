"""Training and the paper's protocol: ``MotionTrainer``, experiment configs, the benchmark and its tables.

Importing the package registers the built-in datasets (``data``: SDD, the generated world, inD, TrajNet; ``l5``:
Level 5) and model types (``model_types``) with ``registry``, which every other module asks.
"""

from . import data, l5, model_types
from .config import ConfigError, ExperimentConfig, load_experiment_config
from .l5 import build_l5_data, open_loop_errors
from .protocol import BenchmarkResult, plan_runs, plot_adaptation, run_benchmark
from .results import GENERALIZATION, ResultsLog, write_tables
from .trainer import LR_SCHEDULES, MotionTrainer, early_stopping, motion_training_arguments


__all__ = [
    "GENERALIZATION",
    "LR_SCHEDULES",
    "BenchmarkResult",
    "ConfigError",
    "ExperimentConfig",
    "MotionTrainer",
    "ResultsLog",
    "build_l5_data",
    "early_stopping",
    "load_experiment_config",
    "motion_training_arguments",
    "open_loop_errors",
    "plan_runs",
    "plot_adaptation",
    "run_benchmark",
    "write_tables",
]
