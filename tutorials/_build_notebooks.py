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
    ("md", """# MoSA in five minutes

Build Y-Net, wrap it with motion style adapters through the standard PEFT API, check that the adapted model starts
identical to the base, save and reload the adapter, merge it, and serve two motion styles from one base model in one
batch. Every check below is an `assert`: a failing one fails `make test`."""),
    ("code", """import tempfile
from pathlib import Path

import torch

import peft_motion  # registers Y-Net with transformers/timm and MoSA with PEFT
from peft import PeftModel, get_peft_model
from peft_motion import MoSAConfig, YNet, YNetConfig

torch.manual_seed(0)
work = Path(tempfile.mkdtemp())
base = YNet(YNetConfig.from_preset("sdd_shortterm")).eval()
base.save_pretrained(work / "base")  # save the base before wrapping: get_peft_model changes a model in place
num_parameters = sum(p.numel() for p in base.parameters())
print(f"Y-Net parameters: {num_parameters:,}")
assert num_parameters == 1_641_381"""),
    ("md", "A toy batch: a 6-class semantic map and the 8 observed-position distance maps, 64×64 pixels."),
    ("code", """B, H, W = 3, 64, 64
scene = torch.nn.functional.one_hot(torch.randint(0, 6, (B, H, W)), 6).permute(0, 3, 1, 2).float()
observed = torch.linspace(10, 30, 8).view(1, 8, 1).expand(B, 8, 2).clone()
observed_maps = base.distance_maps(observed, scene)
with torch.no_grad():
    base_logits = base(scene, observed_maps).goal_logits
assert observed_maps.shape == (B, 8, H, W)"""),
    ("md", """## Wrap with MoSA

`r=1` on all nine encoder convolutions, the authors' setting for Y-Net: 9·r·(C_in + C_out) parameters per 3×3
conv. The adapters' second factor starts at zero, so the wrapped model computes exactly what the base does."""),
    ("code", """model = get_peft_model(YNet.from_pretrained(work / "base").eval(), MoSAConfig(r=1, groups=["encoder"]))
trainable, total = model.get_nb_trainable_parameters()
print(f"trainable {trainable:,} of {total:,}")
with torch.no_grad():
    same = torch.allclose(model(scene, observed_maps).goal_logits, base_logits)
print("identical to the base at initialisation:", same)
assert trainable == 8_190 and same"""),
    ("md", "Two optimisation steps on a made-up future change only the adapter weights."),
    ("code", """future = torch.linspace(30, 50, 12).view(1, 12, 1).expand(B, 12, 2).clone()
frozen = {name: p.detach().clone() for name, p in model.named_parameters() if not p.requires_grad}
optimizer = torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=3e-3)
model.train()
for _ in range(2):
    loss = model(scene, observed_maps, future=future).loss
    optimizer.zero_grad(); loss.backward(); optimizer.step()
model.eval()
print(f"loss {loss.item():.3f}")
assert all(torch.equal(p, frozen[name]) for name, p in model.named_parameters() if name in frozen)
with torch.no_grad():
    adapted_logits = model(scene, observed_maps).goal_logits
assert not torch.allclose(adapted_logits, base_logits)"""),
    ("md", "## Save, reload, merge"),
    ("code", """model.save_pretrained(work / "cyclist")
print(sorted(p.name for p in (work / "cyclist").iterdir()))
reloaded = PeftModel.from_pretrained(YNet.from_pretrained(work / "base").eval(), work / "cyclist")
with torch.no_grad():
    reloaded_logits = reloaded(scene, observed_maps).goal_logits
    merged = reloaded.merge_and_unload()
    merged_logits = merged(scene, observed_maps).goal_logits
print("reloaded equal:", torch.allclose(adapted_logits, reloaded_logits, atol=1e-5))
print("merged equal:", torch.allclose(adapted_logits, merged_logits, atol=1e-4), type(merged).__name__)
assert torch.allclose(adapted_logits, reloaded_logits, atol=1e-5)
assert torch.allclose(adapted_logits, merged_logits, atol=1e-4) and type(merged) is YNet"""),
    ("md", """## Two motion styles, one batch

Load the cyclist adapter and a second one on one base; each sample of a batch names its adapter (`__base__`: none)."""),
    ("code", """served = PeftModel.from_pretrained(YNet.from_pretrained(work / "base").eval(), work / "cyclist", adapter_name="cyclist")
served.add_adapter("truck", MoSAConfig(r=1, groups=["encoder"]))
with torch.no_grad():
    with served.mixed_adapter_batch(["cyclist", "truck", "__base__"]):
        mixed = served(scene, observed_maps).goal_logits
assert torch.allclose(mixed[0], adapted_logits[0], atol=1e-5)  # the cyclist adapter
assert torch.allclose(mixed[2], base_logits[2], atol=1e-5)      # no adapter
assert torch.allclose(mixed[1], base_logits[1], atol=1e-5)      # an untrained adapter: the base"""),
    ("md", """## Sampling 20 futures

`predict` draws 20 goals from the goal heatmap (the MoSA setting: no TTST, no CWS) and decodes a trajectory for each."""),
    ("code", """with torch.no_grad():
    prediction = model.predict(scene, observed_maps, generator=torch.Generator().manual_seed(0))
print(tuple(prediction.trajectories.shape), tuple(prediction.goals.shape))
assert prediction.trajectories.shape == (B, 20, 12, 2) and prediction.goals.shape == (B, 20, 2)"""),
]


DATA_TOUR = [
    ("md", ("# The data: real formats in, batches out\n\nA synthetic style-shift world written in the Stanford Drone "
     "Dataset format, read back by the same reader as the real videos; scene maps, crops and the batch the models "
     "consume; the real SDD videos and the Level 5 scene when `PEFT_MOTION_DATA_ROOT` (default `../shared/data`) "
     "holds them.")),
    ("code", ("import os, tempfile\nfrom pathlib import Path\n\nimport numpy as np\nimport torch\n\n"
     "from peft_motion.data import SceneMaps, TrajectoryCollator, TrajectoryDataset, sdd, synthetic\n\n"
     "world = Path(tempfile.mkdtemp()) / \"world\"\npaths = synthetic.write_world(world, seed=0)\n"
     "sorted(p.name for p in paths[\"sdd\"].iterdir())")),
    ("md", "Short-term windows (every 12th frame of the 30 fps video, 8 observed + 12 future positions), per scene and label."),
    ("code", ("windows = sdd.load_windows(paths[\"sdd\"], cache_dir=None)\nprint(len(windows), \"windows\")\n"
     "for (scene, label), n in sorted(windows.counts().items()):\n    print(f\"{scene:>16} {label:<11} {n}\")\n"
     "assert windows.xy.shape[1:] == (20, 2) and {\"Pedestrian\", \"Biker\"} <= set(windows.label)")),
    ("code", ("speeds = {label: windows.avg_speed[windows.label == label].mean() for label in (\"Pedestrian\", \"Biker\")}\n"
     "print({k: round(float(v), 2) for k, v in speeds.items()}, \"px/frame: the style shift the adapters must learn\")\n"
     "assert speeds[\"Biker\"] > 1.5 * speeds[\"Pedestrian\"]")),
    ("md", ("## Samples and batches\n\nScene maps come from the label masks (one-hot over 6 classes) at resize 0.25; "
     "crop mode cuts a 128×128 window around the last observed position.")),
    ("code", ("bikers = np.flatnonzero(windows.label == \"Biker\")[:8]\n"
     "scene_maps = SceneMaps.sdd(paths[\"sdd\"], windows.scene_id[bikers], resize_factor=0.25)\n"
     "dataset = TrajectoryDataset(windows, scene_maps, indices=bikers, crop_size=128)\n"
     "batch = TrajectoryCollator(template_size=256)([dataset[i] for i in range(4)])\n"
     "assert set(batch) == {\"scene\", \"observed_maps\", \"observed\", \"future\", \"pixel_scale\", \"sample_id\"}\n"
     "{key: tuple(value.shape) for key, value in batch.items()}")),
    ("code", ("%matplotlib inline\nimport matplotlib.pyplot as plt\n\n"
     "fig, axes = plt.subplots(1, 2, figsize=(8, 4))\naxes[0].imshow(batch[\"scene\"][0].argmax(0), cmap=\"tab10\")\n"
     "axes[0].plot(*batch[\"observed\"][0].T, \"w.-\", label=\"observed\")\naxes[0].plot(*batch[\"future\"][0].T, \"r.-\", label=\"future\")\n"
     "axes[0].legend(); axes[0].set_title(\"semantic crop\")\naxes[1].imshow(batch[\"observed_maps\"][0, -1]); axes[1].set_title(\"last observed distance map\")\n"
     "fig.tight_layout()\nplt.show()\nassert batch[\"scene\"].shape == (4, 6, 128, 128) and batch[\"observed_maps\"].shape == (4, 8, 128, 128)")),
    ("md", "## Real data\n\nThe same reader on the real SDD videos, and a Level 5 raster (skipped when the data is absent)."),
    ("code", ("data_root = Path(os.environ.get(\"PEFT_MOTION_DATA_ROOT\", \"../../shared/data\"))\n"
     "if (data_root / \"sdd\").is_dir():\n    real = sdd.load_windows(data_root / \"sdd\", scenes=[\"deathCircle\"], cache_dir=None)\n"
     "    print(len(real), \"real deathCircle windows:\", dict(zip(*np.unique(real.label, return_counts=True))))\n"
     "    assert len(real) > 0 and set(real.scene_id) == {\"deathCircle_2\"}\n"
     "else:\n    print(f\"no SDD data under {data_root} (set PEFT_MOTION_DATA_ROOT)\")")),
    ("code", ("zarr_path = data_root / \"l5\" / \"single_scene.zarr\"\nif zarr_path.is_dir():\n"
     "    import warnings\n    from peft_motion.data.l5 import L5RasterDataset\n\n    with warnings.catch_warnings():\n"
     "        warnings.simplefilter(\"ignore\")  # no semantic map here: zeros, with a warning\n"
     "        item = L5RasterDataset(zarr_path, history_num_frames=0)[50]\n"
     "    print({k: tuple(v.shape) for k, v in item.items() if hasattr(v, \"shape\")})\n"
     "    assert item[\"image\"].shape[-2:] == (224, 224) and item[\"image\"].sum() > 0\n"
     "    plt.figure(figsize=(3, 3)); plt.imshow(item[\"image\"][3:].sum(0)); plt.title(\"agents + ego boxes\"); plt.show()\n"
     "else:\n    print(f\"no Level 5 scene under {data_root}\")")),
]


FEW_SHOT = [
    ("md", ("# The few-shot protocol\n\nPretrain Y-Net on one motion style, then adapt it to another from a handful of "
     "samples with each method — the paper's experiment, here on a small synthetic world and a narrow network so it "
     "runs in a minute on a CPU. `peft-motion benchmark experiments/sdd_ped_to_biker_real.yaml` runs the same protocol "
     "on the real Stanford Drone Dataset videos this project ships with (`shared/data`; "
     "`experiments/sdd_ped_to_biker.yaml` is the paper's setting on the full SDD).")),
    ("code", ("import tempfile\nfrom pathlib import Path\n\nimport torch\n\nfrom peft_motion.data.synthetic import WorldConfig, write_world\n"
     "from peft_motion.training import load_experiment_config, run_benchmark\n\ntorch.set_num_threads(1)\n"
     "work = Path(tempfile.mkdtemp())\nwrite_world(work / \"world\", seed=0, config=WorldConfig(sdd_scenes={\"plaza\": 1}, sdd_duration=400.0, ind_recordings=()))")),
    ("md", ("An experiment is one YAML file: the data (source and target styles), the model, pretraining, the methods "
     "with the paper's learning rates, N_target and seeds. `predictor_bias_init: -8.0` (about -log(64·64)) starts "
     "the heatmaps near the mean of their sum-normalised targets: with the authors' initialisation a model trained "
     "from scratch sits for thousands of steps on a plateau where every prediction is the same.")),
    ("code", ("config_text = f\"\"\"\nname: tutorial\noutput_dir: {work / 'run'}\nshow_progress: false\ntorch_threads: 1\n"
     "data:\n  dataset: synthetic\n  root: {work / 'world'}\n  mode: crop\n  crop_size: 64\n"
     "  source: {{labels: [Pedestrian]}}\n  target: {{labels: [Biker]}}\n  target_val: 6\n  target_test: 12\n"
     "model:\n  type: ynet\n  preset: sdd_shortterm\n  overrides:\n    resize_factor: 0.125\n"
     "    encoder_channels: [8, 8, 16, 16, 16]\n    decoder_channels: [16, 16, 16, 8, 8]\n    predictor_bias_init: -8.0\n"
     "pretrain:\n  epochs: 6\n  learning_rate: 1.0e-3\n  max_train_windows: 200\n"
     "adapt:\n  epochs: 3\n  batch_size: 10\n  n_target: [10]\n  seeds: [1, 2]\n  methods:\n"
     "    full: {{learning_rate: 5.0e-5}}\n    mosa: {{learning_rate: 3.0e-3, r: 3}}\n"
     "evaluation:\n  num_samples: 20\n  num_rounds: 1\n  plot_scenes: 2\n\"\"\"\n"
     "(work / \"tutorial.yaml\").write_text(config_text)\nconfig = load_experiment_config(work / \"tutorial.yaml\")")),
    ("code", ("result = run_benchmark(config)\nprint(result.markdown)\n"
     "assert \"| mosa |\" in result.markdown and \"| full |\" in result.markdown and \"generalization\" in result.markdown")),
    ("md", "Each run is one line of `results.jsonl`; running the benchmark again skips the runs already there."),
    ("code", ("lines = result.results.read_text().splitlines()\nprint(len(lines), \"runs logged\")\n"
     "again = run_benchmark(config)\nassert len(again.results.read_text().splitlines()) == len(lines)")),
    ("md", ("Every benchmark writes its plots: for each method, the pretrained (left) and adapted (right) predictions on "
     "target test windows, and the paper's goal-heatmap difference (red: where adaptation made the goal more likely, "
     "blue: less).")),
    ("code", ("from IPython.display import Image, display\n\n"
     "print([p.name for p in result.plots])\n"
     "assert [p.name for p in result.plots] == [\"curve_full_n10.png\", \"curve_mosa_n10.png\", \"full_n10.png\", \"full_n10_goal_change.png\", \"mosa_n10.png\", \"mosa_n10_goal_change.png\"]\n"
     "assert all(p.stat().st_size > 10_000 for p in result.plots)\n"
     "display(Image(str(result.plots[4])), Image(str(result.plots[5])), Image(str(result.plots[1])))")),
]


REAL_CYCLISTS = [
    ("md", ("# Adapting the zoo's pedestrian base to real cyclists\n\n"
     "`model_zoo/ynet_sdd_trajnet_192` is a Y-Net trained here on the pedestrians of the SDD TrajNet split (128-px crops, "
     "then continued on 192-px crops). This tutorial "
     "adapts it with MoSA to the cyclists of the real SDD videos in `../shared/data` — a scaled-down run of "
     "`experiments/sdd_ped_to_biker_real.yaml` (one seed, N = 10, a few epochs and test windows), so it takes a couple of "
     "minutes on a CPU. Without the data every cell says so and does nothing.")),
    ("code", ("import os\nimport tempfile\nfrom pathlib import Path\n\nimport torch\nimport yaml\n\n"
     "import peft_motion\nfrom peft_motion.training import load_experiment_config, run_benchmark\n\n"
     "torch.set_num_threads(2)\nrepo = Path.cwd().parent\n"
     "sdd_root = Path(os.environ.get(\"PEFT_MOTION_DATA_ROOT\", repo.parent / \"shared\" / \"data\")) / \"sdd\"\n"
     "have_data = (sdd_root / \"annotations\").is_dir()\n"
     "print(\"real SDD videos:\", sdd_root if have_data else f\"not found at {sdd_root}: skipping (set PEFT_MOTION_DATA_ROOT)\")\n"
     "base = peft_motion.zoo.load(\"ynet_sdd_trajnet_192\")\n"
     "assert sum(p.numel() for p in base.parameters()) == 1_641_381")),
    ("md", ("The experiment is the shipped real config with a smaller budget. Its geometry is the base's: resize 0.25 "
     "and a 192-px crop centred 6 steps ahead, large enough for every cyclist's goal to lie inside the input.")),
    ("code", ("work = Path(tempfile.mkdtemp())\n"
     "settings = yaml.safe_load((repo / \"experiments\" / \"sdd_ped_to_biker_real.yaml\").read_text())\n"
     "settings.update(output_dir=str(work / \"run\"), show_progress=False, workers=1, torch_threads=2)\n"
     "settings[\"data\"][\"root\"] = str(sdd_root)\n"
     "settings[\"data\"].pop(\"split_seeds\", None)  # one target split (the shipped benchmark repeats three)\n"
     "settings[\"data\"][\"source\"][\"scenes\"] = [\"quad_3\"]  # the base's own-domain row on one unseen video\n"
     "settings[\"pretrain\"][\"checkpoint\"] = str(repo / \"model_zoo\" / \"ynet_sdd_trajnet_192\")\n"
     "settings[\"adapt\"].update(epochs=3, n_target=[10], seeds=[1])\n"
     "settings[\"adapt\"][\"methods\"] = {\"mosa\": settings[\"adapt\"][\"methods\"][\"mosa\"]}\n"
     "settings[\"evaluation\"].update(num_rounds=1, max_test_windows=10, plot_scenes=3)\n"
     "(work / \"real.yaml\").write_text(yaml.safe_dump(settings))\n"
     "config = load_experiment_config(work / \"real.yaml\") if have_data else None\n"
     "print(config.method(\"mosa\") if config else \"no data: nothing to configure\")")),
    ("md", ("The benchmark: the base on its own domain, its generalization error on the cyclists, MoSA adapted from 10 "
     "cyclists, and constant velocity on the same test windows.")),
    ("code", ("if have_data:\n    result = run_benchmark(config)\n    print(result.markdown)\n"
     "    rows = {line.split(\" | \")[0].strip(\"| \"): line for line in result.markdown.splitlines()[:12] if line.startswith(\"| \")}\n"
     "    assert {\"constant velocity (1 guess)\", \"base on its own domain (source test)\", \"mosa\"} <= set(rows)\n"
     "    fde = lambda name: float(rows[name].split(\" | \")[2].split(\" \")[0])\n"
     "    assert fde(\"generalization error (no adaptation)\") < fde(\"constant velocity (1 guess)\")\n"
     "else:\n    print(\"skipped: no SDD data\")")),
    ("md", ("The goal-heatmap difference of the adapted model: red where MoSA made the goal more likely than the "
     "pedestrian base did, blue where less, with the observed track (black), the truth (green) and the 20 adapted "
     "predictions (gold).")),
    ("code", ("from IPython.display import Image, display\n\n"
     "if have_data:\n    change = next(p for p in result.plots if p.name.endswith(\"_goal_change.png\"))\n"
     "    assert change.stat().st_size > 10_000\n    display(Image(str(change)))\n"
     "else:\n    print(\"skipped: no SDD data\")")),
]


def main() -> None:
    notebooks = {
        "01_quickstart_mosa.ipynb": QUICKSTART,
        "02_data_tour.ipynb": DATA_TOUR,
        "03_few_shot_protocol.ipynb": FEW_SHOT,
        "04_real_cyclists_from_the_zoo.ipynb": REAL_CYCLISTS,
    }
    for name, cells in notebooks.items():
        nbformat.write(_notebook(cells), HERE / name)
        print("wrote", HERE / name)


if __name__ == "__main__":
    main()
