"""The README's Python runs as written, in a fresh process (no peft_motion imported beforehand)."""

import re
import subprocess
import sys
from pathlib import Path


REPO = Path(__file__).resolve().parents[1]


def test_readme_python_blocks_run_as_written(tmp_path):
    blocks = re.findall(r"```python\n(.*?)```", (REPO / "README.md").read_text(), flags=re.DOTALL)
    assert blocks, "the README has no Python block"
    script = tmp_path / "readme.py"
    script.write_text("\n".join(blocks) + "\nprint('README OK')\n")
    done = subprocess.run(
        [sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True, timeout=600, check=False
    )
    assert done.returncode == 0, done.stderr[-3000:]
    assert "README OK" in done.stdout
    assert "trainable params: 8,190" in done.stdout
    assert (tmp_path / "adapters" / "cyclist" / "adapter_config.json").is_file()
    assert (tmp_path / "adapters" / "truck" / "adapter_model.safetensors").is_file()
