"""Training and the paper's protocol: ``MotionTrainer``, experiment configs, the benchmark and its tables.

Four rooms, each changing for its own reasons (ARCHITECTURE.md draws them and their contracts):

- ``schema``: the experiment YAML (``config``) and the registries it is checked against (``registry``: one
  entry per dataset and per model type; ``model_types``: the built-in model types).
- ``datasets``: how each registered dataset becomes an experiment's source/target/validation/test sets
  (``windows``: SDD, the generated world, inD, TrajNet; ``level5``: the Level 5 rasters, with the closed loop).
- ``trainer``: ``MotionTrainer``, the ``transformers.Trainer`` of every task (``peft_motion.tasks``).
- ``benchmark``: the steps of an experiment (``experiment``), the methods × N × seeds protocol (``protocol``),
  its results log and tables (``results``), their statistics (``statistics``), provenance and output lock.

``commands`` is the CLI's training front end. Importing the package registers the built-in datasets and model
types; the modules' paths before the split (``peft_motion.training.config``, ``.data``, ``.l5``, ``.protocol``, …)
still import, with a ``DeprecationWarning``, until the next release.
"""

from peft_motion.deprecation import moved_modules


moved_modules(
    {
        f"{__name__}.{old}": f"{__name__}.{new}"
        for old, new in {
            "config": "schema.config",
            "data": "datasets.windows",
            "l5": "datasets.level5",
            "closed_loop": "datasets.closed_loop",
            "closed_loop_metrics": "datasets.closed_loop_metrics",
            "experiment": "benchmark.experiment",
            "protocol": "benchmark.protocol",
            "results": "benchmark.results",
            "statistics": "benchmark.statistics",
            "provenance": "benchmark.provenance",
            "lock": "benchmark.lock",
        }.items()
    }
)

from .benchmark.protocol import BenchmarkResult, plan_runs, plot_adaptation, run_benchmark  # noqa: E402
from .benchmark.results import GENERALIZATION, ResultsLog, write_tables  # noqa: E402
from .datasets import level5, windows  # noqa: E402  (register the built-in datasets)
from .datasets.level5 import build_l5_data, open_loop_errors  # noqa: E402
from .schema import model_types  # noqa: E402  (registers the built-in model types)
from .schema.config import ConfigError, ExperimentConfig, load_experiment_config  # noqa: E402
from .trainer import LR_SCHEDULES, MotionTrainer, early_stopping, motion_training_arguments  # noqa: E402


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
