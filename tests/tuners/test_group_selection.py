"""Automatic group selection (issue 29): every selector finds the one group that can lower the loss, is seeded,
enumerates each subset once, and its answer is a normal MoSA adapter; bad input names what is available."""

import itertools
import json
from types import SimpleNamespace

import pytest
import torch
import torch.nn.functional as F
from peft import PeftModel, get_peft_model
from torch import nn
from torch.utils.data import default_collate
from tuner_cases import TINY_YNET, TinyConv, tiny_vit, tiny_ynet, tiny_ynet_mod

from peft_motion import MoSAConfig, ViTPlanner, ViTPlannerConfig, YNetModConfig, select_groups
from peft_motion.tuners.mosa import selection as selection_module


GROUPS = ("scene", "agent", "fusion")
WIDTH = 6


class ThreeBranches(nn.Module):
    """Module names of the Y-Net-Mod family, so its scene/agent/fusion groups apply; each group's layer sees one
    row of ``inputs`` and the head sums them, so a group whose row is zero cannot change the output."""

    def __init__(self):
        super().__init__()
        self.config = YNetModConfig(**TINY_YNET)
        self.encoder = nn.Module()
        for name in ("scene_stages", "motion_stages", "fusion_stages"):
            setattr(self.encoder, name, nn.ModuleList([nn.Linear(WIDTH, WIDTH)]))
        self.head = nn.Linear(WIDTH, 2)

    def layers(self):
        return [self.encoder.scene_stages[0], self.encoder.motion_stages[0], self.encoder.fusion_stages[0]]

    def forward(self, inputs, target=None):
        hidden = sum(layer(inputs[:, i]) for i, layer in enumerate(self.layers()))
        output = self.head(hidden)
        return SimpleNamespace(output=output, loss=None if target is None else F.mse_loss(output, target))


def toy_loss(model, batch):
    return model(inputs=batch["inputs"], target=batch["target"]).loss


def toy_windows(signal: str, count: int, seed: int):
    """Windows whose only non-zero input row is ``signal``'s; targets from a teacher whose ``signal`` layer has an
    extra rank-1 term, so a rank-1 adapter on that group (and on no other) can fit them."""
    torch.manual_seed(0)
    student, teacher = ThreeBranches(), ThreeBranches()
    teacher.load_state_dict(student.state_dict())
    generator = torch.Generator().manual_seed(seed)
    row = GROUPS.index(signal)
    with torch.no_grad():
        teacher.layers()[row].weight += torch.outer(torch.randn(WIDTH), torch.randn(WIDTH))
        inputs = torch.zeros(count, len(GROUPS), WIDTH)
        inputs[:, row] = torch.randn(count, WIDTH, generator=generator)
        target = teacher(inputs).output
    return student, [{"inputs": inputs[i], "target": target[i]} for i in range(count)]


def toy_selection(signal="agent", selector="exhaustive", **kwargs):
    model, train = toy_windows(signal, 16, seed=1)
    _, val = toy_windows(signal, 8, seed=2)
    options = {"steps": 25, "lr": 2e-2, "batch_size": 4, "loss_fn": toy_loss, "val_windows": val, **kwargs}
    return model, select_groups(model, train, default_collate, selector=selector, **options)


@pytest.mark.parametrize("selector", selection_module.SELECTORS)
@pytest.mark.parametrize("signal", GROUPS)
def test_every_selector_picks_the_only_group_that_can_lower_the_loss(selector, signal):
    _, result = toy_selection(signal, selector)
    assert result.groups == [signal]
    assert result.scores[signal] > 0
    assert all(result.scores[group] == 0 for group in GROUPS if group != signal)
    assert result.parameters == dict.fromkeys(GROUPS, 2 * WIDTH)  # rank 1: A (1, 6) and B (6, 1)


def test_the_caller_model_is_left_unchanged():
    model, train = toy_windows("agent", 8, seed=1)
    before = {name: p.clone() for name, p in model.state_dict().items()}
    select_groups(model, train, default_collate, selector="probe_prune", steps=3, loss_fn=toy_loss)
    assert model.state_dict().keys() == before.keys()
    assert all(torch.equal(p, before[name]) for name, p in model.state_dict().items())
    assert all(p.requires_grad for p in model.parameters())


def test_exhaustive_search_trains_each_non_empty_subset_once(monkeypatch):
    trained = []
    original = selection_module._Probe.train

    def recording_train(self, groups, steps, lr):
        trained.append(tuple(groups))
        return original(self, groups, steps, lr)

    monkeypatch.setattr(selection_module._Probe, "train", recording_train)
    _, result = toy_selection("fusion", "exhaustive", steps=4)
    subsets = {frozenset(s) for k in (1, 2, 3) for s in itertools.combinations(GROUPS, k)}
    assert len(trained) == 7 and {frozenset(s) for s in trained} == subsets
    assert list(result.subset_losses) == trained
    assert result.steps == 7 * 4
    # the subsets that contain the signal group tie; the fewest parameters win
    assert result.subset_losses[("fusion",)] == result.subset_losses[GROUPS]

    trained.clear()
    _, result = toy_selection("fusion", "exhaustive", steps=4, max_groups=2)
    assert len(trained) == 6 and all(len(s) <= 2 for s in trained)
    trained.clear()
    _, result = toy_selection("fusion", "exhaustive", steps=4, max_parameters=2 * WIDTH)
    assert sorted(trained) == sorted((group,) for group in GROUPS)


def ynet_windows(model, count: int, seed: int):
    generator = torch.Generator().manual_seed(seed)
    cfg = model.config
    windows = []
    for _ in range(count):
        scene = torch.rand(1, cfg.semantic_classes, 32, 32, generator=generator)
        observed = torch.rand(1, cfg.obs_len, 2, generator=generator) * 31
        windows.append(
            {
                "scene": scene[0],
                "observed_maps": model.distance_maps(observed, scene)[0],
                "future": (torch.rand(cfg.pred_len, 2, generator=generator) * 31),
            }
        )
    return windows


def ynet_mod_selection(selector, seed, **kwargs):
    torch.manual_seed(0)
    model = tiny_ynet_mod().eval()
    train, val = ynet_windows(model, 4, seed=1), ynet_windows(model, 2, seed=2)
    options = {"steps": 2, "batch_size": 2, "val_windows": val, "keep_fraction": 0.0, **kwargs}
    return model, select_groups(model, train, default_collate, selector=selector, seed=seed, **options)


def test_selection_on_y_net_mod_is_deterministic_for_a_seed():
    _, first = ynet_mod_selection("probe_prune", seed=3)
    _, again = ynet_mod_selection("probe_prune", seed=3)
    _, other = ynet_mod_selection("probe_prune", seed=4)
    assert first.candidates == list(GROUPS)
    assert first.scores == again.scores and first.groups == again.groups and first.base_loss == again.base_loss
    assert first.scores != other.scores  # the seed draws the adapters and the batch order
    assert first.steps == 2 and first.batches > 2 and first.seconds > 0
    assert json.loads(json.dumps(first.to_dict()))["groups"] == first.groups  # a run can log the report


def image_windows(count: int):
    generator = torch.Generator().manual_seed(0)
    return [{"x": torch.randn(3, 32, 32, generator=generator), "y": torch.randn(6, generator=generator)}] * count


def image_loss(model, batch):
    return F.mse_loss(model(batch["x"]), batch["y"])


@pytest.mark.parametrize(
    ("build", "windows", "loss_fn", "expected"),
    [
        (
            tiny_ynet,
            lambda model: ynet_windows(model, 2, seed=1),
            selection_module.default_loss,
            [f"stage{i}" for i in range(5)],
        ),
        (tiny_vit, lambda model: image_windows(2), image_loss, ["blocks.0", "blocks.1"]),
    ],
    ids=["ynet", "vit"],
)
def test_the_groups_each_family_declares_are_scored(build, windows, loss_fn, expected):
    torch.manual_seed(0)
    model = build().eval()
    result = select_groups(model, windows(model), default_collate, batch_size=2, loss_fn=loss_fn, keep_fraction=0.0)
    assert result.candidates == expected == list(result.scores)
    assert all(score > 0 for score in result.scores.values()) and result.groups == expected


def planner_windows(count: int):
    generator = torch.Generator().manual_seed(0)
    return [
        {
            "image": torch.rand(5, 32, 32, generator=generator),
            "target_positions": torch.randn(12, 2, generator=generator),
            "target_yaws": torch.randn(12, 1, generator=generator),
            "target_availabilities": torch.ones(12),
        }
        for _ in range(count)
    ]


def test_the_l5_planner_s_twelve_blocks_are_scored_with_its_own_loss_and_too_many_for_exhaustive_search():
    torch.manual_seed(0)
    planner = ViTPlanner(ViTPlannerConfig(image_size=32)).eval()
    result = select_groups(planner, planner_windows(2), default_collate, batch_size=2, max_groups=3)
    assert result.candidates == [f"blocks.{i}" for i in range(12)]
    assert all(score > 0 for score in result.scores.values())
    assert len(result.groups) == 3 and set(result.groups) <= set(result.candidates)
    best = sorted(result.scores, key=result.scores.get)[-3:]
    assert set(result.groups) == set(best)
    with pytest.raises(ValueError, match=r"would train 4095 subsets .*or another selector"):
        select_groups(planner, planner_windows(2), default_collate, selector="exhaustive", batch_size=2)


def test_a_selected_config_saves_and_reloads_as_a_normal_mosa_adapter(tmp_path):
    model, result = ynet_mod_selection("sensitivity", seed=0)
    config = result.config(r=2)
    assert config.groups == result.groups and result.groups
    peft_model = get_peft_model(model, config)
    with torch.no_grad():
        for name, param in peft_model.named_parameters():
            if "mosa_B" in name:
                param.normal_(generator=torch.Generator().manual_seed(len(name)))
    window = ynet_windows(model, 1, seed=5)[0]
    scene, observed_maps = window["scene"], window["observed_maps"]
    expected = peft_model(scene=scene[None], observed_maps=observed_maps[None]).goal_logits
    peft_model.save_pretrained(tmp_path)

    assert MoSAConfig.from_pretrained(tmp_path).groups == result.groups
    torch.manual_seed(0)
    loaded = PeftModel.from_pretrained(tiny_ynet_mod().eval(), tmp_path)
    assert loaded.peft_config["default"].groups == result.groups
    assert torch.allclose(loaded(scene=scene[None], observed_maps=observed_maps[None]).goal_logits, expected)


def test_groups_auto_in_the_config_points_to_select_groups():
    with pytest.raises(ValueError, match=r"select_groups\(model, train_windows, collator"):
        MoSAConfig(groups="auto")


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"max_parameters": 5}, r"max_parameters=5 admits no group: .*'scene': 12, 'agent': 12, 'fusion': 12"),
        ({"max_groups": 0}, r"`max_groups` must be a positive integer"),
        ({"batch_size": 17}, r"16 training windows are fewer than one batch \(batch_size=17\)"),
        ({"candidates": ["agent", "wheels"]}, r"Unknown group 'wheels' .* valid groups: scene, agent, fusion"),
        ({"candidates": ["encoder", "agent"]}, r"must not overlap: 'encoder' and 'agent'"),
        ({"selector": "greedy"}, r"Unknown selector 'greedy'; available: sensitivity, probe_prune, exhaustive"),
        ({"max_subsets": 3}, r"would train 7 subsets \(more than max_subsets=3\)"),
        ({"val_windows": []}, r"`val_windows` is empty"),
    ],
)
def test_bad_input_names_what_is_available(options, message):
    with pytest.raises(ValueError, match=message):
        toy_selection("agent", **options)


def test_a_model_without_groups_is_refused_with_the_families_that_have_them():
    samples = [{"x": torch.zeros(3, 8, 8)} for _ in range(4)]
    with pytest.raises(ValueError, match=r"TinyConv declares no module groups .*ynet_mod: scene, agent, fusion"):
        select_groups(TinyConv(), samples, default_collate, loss_fn=lambda m, b: m(b["x"]).sum())


def test_no_group_that_matters_is_an_error_not_a_guess():
    model, train = toy_windows("agent", 8, seed=1)
    for window in train:
        window["inputs"] = torch.zeros_like(window["inputs"])  # no group sees any signal
    with pytest.raises(ValueError, match=r"No candidate group lowers the loss .*scene: 0"):
        select_groups(model, train, default_collate, loss_fn=toy_loss)
