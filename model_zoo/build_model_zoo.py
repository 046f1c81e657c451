"""Regenerate the model-zoo folders: one per architecture x preset, with ``config.json`` and a model card.

    python model_zoo/build_model_zoo.py

No weights are written: they come from converting the authors' checkpoints (see each card).
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from peft_motion import YNet, YNetConfig, YNetMod, YNetModConfig


ZOO = Path(__file__).resolve().parent

ARCHITECTURES = {
    "ynet": (YNet, YNetConfig, "Y-Net", "one encoder over the semantic map and the observed distance maps"),
    "ynet_mod": (
        YNetMod,
        YNetModConfig,
        "Y-Net-Mod",
        "separate scene and agent-motion encoders (half width each) fused after H/4, then shared stages",
    ),
}

DATASETS = {
    "sdd": ("Stanford Drone Dataset (SDD)", "original reference-image pixels"),
    "ind": ("inD", "pixels of the inD background image (0.152 m/px in scene 1, 0.098 m/px in scenes 2-4)"),
}

#: the authors' checkpoint files (names from their scripts) that fit each folder's architecture and horizon
CHECKPOINTS = {
    "ynet_sdd_shortterm": ["ckpts/sdd__ynet__ped.pt (SDD pedestrians; the ped -> cyclist experiment)"],
    "ynet_ind_longterm": [
        "ckpts/inD__ynet__ped.pt (inD pedestrians of scenes 2, 3, 4; the scene 234 -> 1 experiment)"
    ],
    "ynet_ind_shortterm": ["ckpts/inD__ynet__car.pt (inD cars, going by the name)"],
    "ynet_mod_sdd_shortterm": [
        "ckpts/sdd__ynetmod__biker.pt (slow bikers of deathCircle 0, 1, 3; the low -> high speed experiment)",
        "ckpts/sdd__ynetmod__ped2biker.pt",
    ],
    "ynet_mod_ind_shortterm": ["ckpts/inD__ynetmod__car.pt (scene 1 cars; the car -> truck/bus experiment)"],
    "ynet_mod_ind_longterm": [
        "ckpts/inD__ynetmod__ped.pt (pedestrians of scenes 2, 3, 4)",
        "ckpts/inD__ynetmod__ped2ped_scene124to3.pt",
        "ckpts/inD__ynetmod__ped2ped_scene134to2.pt",
    ],
}


def model_card(name: str, arch: str, preset: str, config: YNetConfig, num_parameters: int) -> str:
    model_cls, _, title, encoder = ARCHITECTURES[arch]
    dataset, units = DATASETS[preset.split("_")[0]]
    horizon = "short-term" if config.pred_len == 12 else "long-term"
    checkpoints = CHECKPOINTS.get(name, [])
    files = (
        "\n".join(f"- `{c}`" for c in checkpoints)
        if checkpoints
        else "- none of the authors' shipped checkpoints has this architecture and horizon; train one with "
        "`peft_motion` or convert your own."
    )
    example = checkpoints[0].split(" ")[0] if checkpoints else "path/to/checkpoint.pt"
    return f"""---
library_name: transformers
license: apache-2.0
tags:
- trajectory-forecasting
- {arch.replace("_", "-")}
- mosa
- peft_motion
pipeline_tag: other
---

# {title}, {dataset} {horizon} (`{name}`)

{title} as used in *Motion Style Transfer: Modular Low-Rank Adaptation for Deep Motion Forecasting*
(Kothari, Li, Liu, Alahi; CoRL 2022): {encoder}; a goal decoder and a trajectory decoder (U-Nets) predict
per-step heatmap logits. This folder holds the configuration of the authors' `{preset}` setup
(`config/{preset.replace("ind", "inD")}_*.yaml` in vita-epfl/motion-style-transfer), not weights.

| field | value |
|---|---|
| model_type | `{config.model_type}` |
| parameters | {num_parameters:,} (without the segmentation network) |
| observed / predicted steps | {config.obs_len} / {config.pred_len} |
| waypoints (step indices; the last is the goal) | {config.waypoints} |
| resize factor (original -> model pixels) | {config.resize_factor} |
| heatmap template size | {config.heatmap_template_size} |
| goal temperature | {config.temperature} |
| goals per agent (K) | {config.num_goals} (TTST {"on" if config.use_ttst else "off"}, CWS {"on" if config.use_cws else "off"}, as in MoSA) |
| input | semantic map ({config.semantic_classes} classes) + {config.obs_len} observed distance maps, H and W multiples of 32 |
| metric units | {units} |

## How to load

`import peft_motion` first: it registers `{config.model_type}` with transformers' Auto classes and timm (there is no
plugin discovery).

```python
import peft_motion  # registers the model types
from transformers import AutoConfig, AutoModel

config = AutoConfig.from_pretrained("model_zoo/{name}")
model = AutoModel.from_config(config)  # random weights with the authors' architecture
```

The same architecture from timm: `timm.create_model("{name}")`.

## Weights: convert the authors' checkpoints

The weights come from the authors' checkpoints (Google-Drive zip of vita-epfl/motion-style-transfer), converted once:

```python
import peft_motion
from transformers import AutoConfig
from peft_motion import {model_cls.__name__}

config = AutoConfig.from_pretrained("model_zoo/{name}")
model = {model_cls.__name__}.from_official_checkpoint("{example}", config=config)
# writes config.json + model.safetensors, loadable with AutoModel.from_pretrained
model.save_pretrained("converted/{name}")
```

`from_official_checkpoint` reads plain state dicts only (`torch.load(weights_only=True)`); a whole pickled module
needs `allow_pickle=True` and trusted files. It drops the segmentation network's keys and checks every key and
shape against this configuration. Checkpoints that fit this folder:

{files}

The semantic map comes from the authors' segmentation networks (`sdd_segmentation.pth`, `inD_segmentation.pth`),
which are not part of this model.
"""


def _write_atomically(path: Path, text: str) -> None:
    with tempfile.NamedTemporaryFile("w", dir=path.parent, delete=False, suffix=".tmp") as handle:
        handle.write(text)
    os.replace(handle.name, path)


def build(root: Path = ZOO) -> list[Path]:
    """Write every folder under ``root``; returns the folders."""
    folders = []
    for arch, (model_cls, config_cls, _, _) in ARCHITECTURES.items():
        for preset in config_cls.preset_names:
            name = f"{arch}_{preset}"
            config = config_cls.from_preset(preset)
            folder = root / name
            folder.mkdir(parents=True, exist_ok=True)
            config.save_pretrained(folder)
            num_parameters = model_cls(config).num_parameters()
            _write_atomically(folder / "README.md", model_card(name, arch, preset, config, num_parameters))
            folders.append(folder)
    return folders


if __name__ == "__main__":
    for folder in build():
        print(folder.relative_to(ZOO.parent))
