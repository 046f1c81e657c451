"""Makes ``tuner_cases`` importable (threads are set for the whole suite in ``tests/conftest.py``)."""

import sys
from pathlib import Path


sys.path.insert(0, str(Path(__file__).parent))
