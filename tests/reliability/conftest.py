"""Fixtures shared by the reliability tests."""

import pytest


@pytest.fixture
def l5_copy(tmp_path):
    """A writable copy of the shared real Level 5 zarr (skips without it)."""
    import os
    import shutil
    from pathlib import Path

    real = Path(os.environ.get("PEFT_MOTION_DATA_ROOT", Path(__file__).resolve().parents[3] / "shared" / "data"))
    source = real / "l5" / "single_scene.zarr"
    if not source.is_dir():
        pytest.skip(f"no Level 5 zarr at {source} (set PEFT_MOTION_DATA_ROOT)")
    shutil.copytree(source, tmp_path / "scene.zarr")
    return tmp_path / "scene.zarr"
