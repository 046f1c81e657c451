"""Tiny models run faster on one thread than two on a loaded machine (no oversubscription); ``cases`` importable."""

import sys
from pathlib import Path

import torch


sys.path.insert(0, str(Path(__file__).parent))
torch.set_num_threads(1)
