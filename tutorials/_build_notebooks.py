"""Writes the tutorial notebooks from the cell sources below (outputs stripped; CI executes them with nbmake).

Run ``python tutorials/_build_notebooks.py`` after editing a tutorial here, so the .ipynb files stay in step.
"""

from pathlib import Path

import nbformat


HERE = Path(__file__).parent


def _notebook(cells: list[tuple[str, str]]) -> nbformat.NotebookNode:
    nb = nbformat.v4.new_notebook()
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nb.cells = [
        nbformat.v4.new_markdown_cell(src) if kind == "md" else nbformat.v4.new_code_cell(src) for kind, src in cells
    ]
    return nb


QUICKSTART = [
    ("md", "# MoSA in five minutes\n\nBuild Y-Net, wrap it with motion style adapters through the standard PEFT API, "
     "check that the adapted model starts identical to the base, save and reload the adapter, merge it, and serve "
     "two motion styles from one base model in one batch."),
    ("code", "import torch\n\nimport peft_motion  # registers Y-Net with transformers/timm and MoSA with PEFT\n"
     "from peft import PeftModel, get_peft_model\nfrom peft_motion import MoSAConfig, YNet, YNetConfig\n\n"
     "torch.manual_seed(0)\nconfig = YNetConfig.from_preset(\"sdd_shortterm\")\nbase = YNet(config).eval()\n"
     "print(f\"Y-Net parameters: {sum(p.numel() for p in base.parameters()):,}\")"),
    ("md", "A toy batch: a 6-class semantic map and the 8 observed-position distance maps, 64×64 pixels."),
    ("code", "from peft_motion.models.ynet.heatmaps import crop_heatmaps, distance_template\n\n"
     "B, H, W = 2, 64, 64\nscene = torch.nn.functional.one_hot(torch.randint(0, 6, (B, H, W)), 6).permute(0, 3, 1, 2).float()\n"
     "observed = torch.linspace(10, 30, 8).view(1, 8, 1).expand(B, 8, 2).clone()\n"
     "observed_maps = crop_heatmaps(distance_template(256), observed, H, W)\nscene.shape, observed_maps.shape"),
    ("md", "## Wrap with MoSA\n\n`r=1` on all nine encoder convolutions, the authors' setting for Y-Net: "
     "9·r·(C_in + C_out) parameters per 3×3 conv."),
    ("code", "model = get_peft_model(YNet(config).eval(), MoSAConfig(r=1, groups=[\"encoder\"]))\n"
     "model.base_model.model.load_state_dict(base.state_dict(), strict=False)\nmodel.print_trainable_parameters()\n"
     "with torch.no_grad():\n    same = torch.allclose(model(scene, observed_maps).goal_logits, base(scene, observed_maps).goal_logits)\n"
     "print(\"identical to the base at initialisation:\", same)"),
    ("md", "One optimisation step on a random future changes only the adapter weights."),
    ("code", "future = torch.linspace(30, 50, 12).view(1, 12, 1).expand(B, 12, 2).clone()\n"
     "optimizer = torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=3e-3)\n"
     "for _ in range(2):\n    loss = model(scene, observed_maps, future=future).loss\n    optimizer.zero_grad(); loss.backward(); optimizer.step()\n"
     "print(f\"loss {loss.item():.3f}\")"),
    ("md", "## Save, reload, merge"),
    ("code", "import tempfile, os\n\nfolder = tempfile.mkdtemp()\nmodel.save_pretrained(folder)\nprint(sorted(os.listdir(folder)))\n"
     "reloaded = PeftModel.from_pretrained(YNet(config).eval(), folder)\n"
     "reloaded.base_model.model.load_state_dict(base.state_dict(), strict=False)\n"
     "with torch.no_grad():\n    a = model(scene, observed_maps).goal_logits\n    b = reloaded(scene, observed_maps).goal_logits\n"
     "    merged = reloaded.merge_and_unload()\n    c = merged(scene, observed_maps).goal_logits\n"
     "print(\"reloaded equal:\", torch.allclose(a, b, atol=1e-5), \"| merged equal:\", torch.allclose(a, c, atol=1e-4), type(merged).__name__)"),
    ("md", "## Sampling 20 futures\n\n`predict` draws 20 goals from the goal heatmap (the MoSA setting: no TTST, "
     "no CWS) and decodes a trajectory for each."),
    ("code", "with torch.no_grad():\n    prediction = model.predict(scene, observed_maps, generator=torch.Generator().manual_seed(0))\n"
     "prediction.trajectories.shape, prediction.goals.shape"),
]


def main() -> None:
    notebooks = {"01_quickstart_mosa.ipynb": QUICKSTART}
    for name, cells in notebooks.items():
        nbformat.write(_notebook(cells), HERE / name)
        print("wrote", HERE / name)


if __name__ == "__main__":
    main()
