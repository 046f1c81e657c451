"""Automatic choice of the module groups MoSA adapts, the limitation the paper ends on (a person picks them).

:func:`select_groups` scores the disjoint groups a model declares (:data:`~.presets.SELECTABLE_GROUPS`: Y-Net-Mod
``scene``/``agent``/``fusion``, Y-Net ``stage0``.., ViT ``blocks.N``) using only the few-shot training windows and,
when given, the validation windows, and returns the chosen groups with a :class:`GroupSelection` report. Selectors:
``"sensitivity"`` (one backward pass at initialisation, where B = 0: a group's score is the mean squared gradient of
the loss w.r.t. its adapters' B per parameter, i.e. the first-order loss decrease per parameter of a gradient step,
AdaLoRA-style), ``"probe_prune"`` (adapters on every group trained for ``steps``; a group's score is the loss increase
when its adapter is zeroed, the authors' post-hoc analysis run before the real training) and ``"exhaustive"`` (every
admissible non-empty subset trained for the same ``steps`` and scored by its loss: the reference). Every selector
works on a copy of the model with one seeded injection of adapters on all candidates, so a group starts from the same
adapter in every trial and the answer is a function of the windows and the seed. A PEFT config holds no data, so
``MoSAConfig(groups="auto")`` cannot run a selection inside ``get_peft_model``; the documented path is
``MoSAConfig(groups=selection.groups, ...)`` (or ``selection.config()``), which saves and loads as any MoSA adapter.
"""

from __future__ import annotations

import copy
import itertools
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import torch
from peft import get_peft_model
from torch import nn

from .config import MoSAConfig
from .model import MoSAModel
from .presets import resolve_groups, selectable_groups


SELECTORS = ("sensitivity", "probe_prune", "exhaustive")
_ADAPTER = "default"


@dataclass
class GroupSelection:
    """What :func:`select_groups` chose and why.

    ``scores`` (higher: the group matters more) are, per selector: the per-parameter squared gradient w.r.t. B
    (``sensitivity``), the loss increase when the group's adapter is zeroed (``probe_prune``), the loss decrease of
    the group trained alone (``exhaustive``). ``subset_losses`` (exhaustive only) holds the scored loss of every
    subset trained, ``base_loss`` the scored loss without adaptation; ``seconds``, ``steps`` (optimizer steps) and
    ``batches`` (forward passes) are the selection's cost.
    """

    groups: list[str]
    selector: str
    candidates: list[str]
    scores: dict[str, float]
    parameters: dict[str, int]
    seconds: float
    steps: int
    batches: int
    train_windows: int
    val_windows: int | None
    base_loss: float | None = None
    subset_losses: dict[tuple[str, ...], float] = field(default_factory=dict)
    template: MoSAConfig = field(default_factory=MoSAConfig, repr=False)

    def config(self, **overrides) -> MoSAConfig:
        """The MoSA config of the selection's template with ``groups`` set to the chosen groups."""
        return replace(self.template, groups=list(self.groups), target_modules=None, **overrides)

    def to_dict(self) -> dict:
        """The report as JSON-ready values (subsets written ``"scene+fusion"``), for a run's log."""
        return {
            "groups": list(self.groups),
            "selector": self.selector,
            "candidates": list(self.candidates),
            "scores": dict(self.scores),
            "parameters": dict(self.parameters),
            "seconds": self.seconds,
            "steps": self.steps,
            "batches": self.batches,
            "train_windows": self.train_windows,
            "val_windows": self.val_windows,
            "base_loss": self.base_loss,
            "subset_losses": {"+".join(subset): loss for subset, loss in self.subset_losses.items()},
        }


def default_loss(model: nn.Module, batch: dict) -> torch.Tensor:
    """The loss :class:`~peft_motion.training.MotionTrainer` trains on, for a collated batch (its task's training
    forward, :mod:`peft_motion.tasks`)."""
    from peft_motion.tasks import training_forward

    return training_forward(model, batch).loss


def _to_device(batch, device: torch.device):
    if isinstance(batch, torch.Tensor):
        return batch.to(device)
    if isinstance(batch, dict):
        return {key: _to_device(value, device) for key, value in batch.items()}
    return batch


class _Probe:
    """A copy of the model with adapters on every candidate group (seeded), and the passes selection makes on it."""

    def __init__(self, model, candidates, template, train, val, collator, loss_fn, batch_size, seed):
        layer_types = tuple(MoSAModel.layers_mapping)
        base = copy.deepcopy(model)
        layers = {group: resolve_groups(base, None, [group], layer_types)[0] for group in candidates}
        owner: dict[str, str] = {}
        for group, names in layers.items():
            for name in names:
                if name in owner:
                    disjoint = ", ".join(selectable_groups(base, layer_types))
                    raise ValueError(
                        f"Candidate groups must not overlap: {owner[name]!r} and {group!r} both cover {name!r}; "
                        f"pick disjoint groups (the model's selectable groups: {disjoint})."
                    )
                owner[name] = group
        self.device = next(model.parameters()).device
        with torch.random.fork_rng(devices=[self.device] if self.device.type == "cuda" else []):
            torch.manual_seed(seed)
            self.model = get_peft_model(base, replace(template, groups=list(candidates), target_modules=None))
        inner = self.model.base_model.model
        modules = {group: [inner.get_submodule(name) for name in names] for group, names in layers.items()}
        #: per group, the B factors of its adapters (zero at initialisation) and all its adapter parameters
        self.b_factors = {group: [m.mosa_B[_ADAPTER] for m in mods] for group, mods in modules.items()}
        self.adapters = {
            group: [m.mosa_A[_ADAPTER] for m in mods] + self.b_factors[group] for group, mods in modules.items()
        }
        adapter_params = [p for params in self.adapters.values() for p in params]
        adapter_ids = {id(p) for p in adapter_params}
        self.shared = [p for p in self.model.parameters() if p.requires_grad and id(p) not in adapter_ids]
        self.initial = [(p, p.detach().clone()) for p in adapter_params + self.shared]
        self.train_set, self.collator, self.loss_fn = train, collator, loss_fn
        self.batch_size, self.seed = batch_size, seed
        self.train_batches = self._fixed_batches(train)
        self.val_batches = self.train_batches if val is None else self._fixed_batches(val)
        self.steps = self.batches = 0

    def parameters_of(self, group: str) -> int:
        return sum(p.numel() for p in self.adapters[group])

    def _fixed_batches(self, dataset) -> list[tuple[int, dict]]:
        chunks = [range(i, min(i + self.batch_size, len(dataset))) for i in range(0, len(dataset), self.batch_size)]
        return [(len(c), _to_device(self.collator([dataset[i] for i in c]), self.device)) for c in chunks]

    def reset(self, trainable: Sequence[str]) -> list[nn.Parameter]:
        """Restore the initial adapters; only ``trainable`` groups' adapters (and shared parameters) train."""
        with torch.no_grad():
            for param, value in self.initial:
                param.copy_(value)
        for group, params in self.adapters.items():
            for param in params:
                param.requires_grad_(group in trainable)
                param.grad = None
        for param in self.shared:
            param.requires_grad_(True)
        return [p for group in trainable for p in self.adapters[group]] + self.shared

    def loss(self, batches: list[tuple[int, dict]] | None = None) -> float:
        """The mean loss over ``batches`` (default: the scoring windows), in eval mode."""
        batches = self.val_batches if batches is None else batches
        self.model.eval()
        total = sum(size for size, _ in batches)
        with torch.no_grad():
            value = sum(float(self.loss_fn(self.model, batch)) * size for size, batch in batches) / total
        self.batches += len(batches)
        return value

    def train(self, groups: Sequence[str], steps: int, lr: float) -> None:
        """Train the adapters of ``groups`` from their initial values for ``steps`` seeded Adam steps."""
        params = self.reset(groups)
        optimizer = torch.optim.Adam(params, lr=lr)
        generator = torch.Generator().manual_seed(self.seed)
        self.model.train()
        order: list[int] = []
        for _ in range(steps):
            if len(order) < self.batch_size:
                order += torch.randperm(len(self.train_set), generator=generator).tolist()
            chunk, order = order[: self.batch_size], order[self.batch_size :]
            batch = _to_device(self.collator([self.train_set[i] for i in chunk]), self.device)
            optimizer.zero_grad(set_to_none=True)
            self.loss_fn(self.model, batch).backward()
            optimizer.step()
        self.steps += steps
        self.batches += steps


def _sensitivity(probe: _Probe) -> dict[str, float]:
    """Per group, the squared gradient of the mean training loss w.r.t. its B factors, per parameter (B = 0)."""
    probe.reset(())
    for param in probe.shared:
        param.requires_grad_(False)
    for factors in probe.b_factors.values():
        for param in factors:
            param.requires_grad_(True)
    probe.model.eval()
    total = sum(size for size, _ in probe.train_batches)
    for size, batch in probe.train_batches:
        (probe.loss_fn(probe.model, batch) * (size / total)).backward()
    probe.batches += len(probe.train_batches)
    scores = {
        group: sum(float(p.grad.pow(2).sum()) for p in factors if p.grad is not None) / sum(p.numel() for p in factors)
        for group, factors in probe.b_factors.items()
    }
    probe.reset(())
    return scores


def _probe_prune(probe: _Probe, candidates: list[str], steps: int, lr: float) -> tuple[dict[str, float], float]:
    base = probe.loss()
    probe.train(candidates, steps, lr)
    trained = probe.loss()
    scores = {}
    for group in candidates:
        factors = probe.b_factors[group]
        saved = [p.detach().clone() for p in factors]
        with torch.no_grad():
            for param in factors:
                param.zero_()
        scores[group] = probe.loss() - trained
        with torch.no_grad():
            for param, value in zip(factors, saved):
                param.copy_(value)
    return scores, base


def _subsets(candidates, parameters, max_groups, max_parameters) -> list[tuple[str, ...]]:
    """The admissible non-empty subsets of ``candidates``, each once, smallest first (in candidate order)."""
    largest = len(candidates) if max_groups is None else min(max_groups, len(candidates))
    subsets = itertools.chain.from_iterable(itertools.combinations(candidates, k) for k in range(1, largest + 1))
    return [s for s in subsets if max_parameters is None or sum(parameters[g] for g in s) <= max_parameters]


def _keep(scores, parameters, keep_fraction, max_groups, max_parameters) -> list[str]:
    """The groups whose score is positive and at least ``keep_fraction`` of the best, best first within the budget."""
    shown = ", ".join(f"{group}: {score:.3g}" for group, score in scores.items())
    top = max(scores.values())
    if not top > 0:
        raise ValueError(
            f"No candidate group lowers the loss on these windows (scores {shown}); check that the windows carry "
            "the target style and the loss depends on the adapted groups, or try another selector."
        )
    chosen: list[str] = []
    used = 0
    for group in sorted(scores, key=lambda g: -scores[g]):
        if scores[group] <= 0 or scores[group] < keep_fraction * top:
            break
        if max_groups is not None and len(chosen) >= max_groups:
            break
        if max_parameters is not None and used + parameters[group] > max_parameters:
            continue
        chosen.append(group)
        used += parameters[group]
    if not chosen:
        raise ValueError(
            f"No group that matters (scores {shown}) fits max_parameters={max_parameters} (adapter parameters: "
            f"{parameters}); raise max_parameters."
        )
    return [group for group in scores if group in chosen]


def _check_budget(parameters: dict[str, int], max_groups: int | None, max_parameters: int | None) -> None:
    if max_groups is not None and (isinstance(max_groups, bool) or not isinstance(max_groups, int) or max_groups < 1):
        raise ValueError(f"`max_groups` must be a positive integer or None, got {max_groups!r}.")
    if max_parameters is not None and max_parameters < min(parameters.values()):
        raise ValueError(
            f"max_parameters={max_parameters} admits no group: the adapter parameters per group are {parameters}; "
            f"raise it to at least {min(parameters.values())} or lower the rank `r`."
        )


def select_groups(
    model: nn.Module,
    train_windows,
    collator: Callable[[list], dict],
    *,
    selector: str = "sensitivity",
    val_windows=None,
    candidates: Sequence[str] | None = None,
    config: MoSAConfig | None = None,
    max_groups: int | None = None,
    max_parameters: int | None = None,
    keep_fraction: float = 0.1,
    steps: int = 20,
    lr: float = 3e-3,
    batch_size: int = 4,
    tolerance: float = 1e-6,
    max_subsets: int = 127,
    seed: int = 0,
    loss_fn: Callable[[nn.Module, dict], torch.Tensor] = default_loss,
) -> GroupSelection:
    """Choose the MoSA groups of ``model`` from the few-shot ``train_windows`` (and ``val_windows``, if given).

    Args:
        model: a model whose family declares groups (Y-Net, Y-Net-Mod, timm ViT); it is not modified.
        train_windows, val_windows: map-style datasets (``len`` and ``[i]``) whose samples ``collator`` batches.
            Only these are read: pass the target domain's training (and validation) windows, never its test set.
            Without ``val_windows``, probe-and-prune and exhaustive score on the training windows, which favours
            larger subsets.
        selector: ``"sensitivity"``, ``"probe_prune"`` or ``"exhaustive"`` (see the module docstring).
        candidates: groups to choose among (default: the model's selectable groups); they must not overlap.
        config: the MoSA settings of the adapters (rank, layout, ...); its groups are replaced by the candidates.
        max_groups, max_parameters: the budget: at most this many groups / adapter parameters in the answer.
        keep_fraction: sensitivity and probe-and-prune keep the groups whose score is at least this share of the best.
        steps, lr, batch_size: the Adam training budget per trial (probe-and-prune: one; exhaustive: one per subset).
        tolerance: exhaustive: subsets within this relative loss of the best tie; the fewest parameters win.
        max_subsets: exhaustive refuses to train more subsets than this.
        seed: seeds the adapters' initialisation and the batch order; the same seed gives the same answer.
        loss_fn: ``loss_fn(model, batch) -> scalar``; default: the loss :class:`MotionTrainer` trains on.
    """
    start = time.perf_counter()
    if selector not in SELECTORS:
        raise ValueError(f"Unknown selector {selector!r}; available: {', '.join(SELECTORS)}.")
    if isinstance(batch_size, bool) or not isinstance(batch_size, int) or batch_size < 1:
        raise ValueError(f"`batch_size` must be a positive integer, got {batch_size!r}.")
    if len(train_windows) < batch_size:
        raise ValueError(
            f"{len(train_windows)} training windows are fewer than one batch (batch_size={batch_size}); lower "
            f"batch_size to at most {len(train_windows)} or give more windows."
        )
    if val_windows is not None and len(val_windows) == 0:
        raise ValueError("`val_windows` is empty; pass None to score on the training windows.")
    if selector != "sensitivity" and (isinstance(steps, bool) or not isinstance(steps, int) or steps < 1):
        raise ValueError(f"`steps` must be a positive integer for selector {selector!r}, got {steps!r}.")
    if not 0.0 <= keep_fraction <= 1.0:
        raise ValueError(f"`keep_fraction` must be in [0, 1], got {keep_fraction!r}.")
    template = MoSAConfig() if config is None else config
    layer_types = tuple(MoSAModel.layers_mapping)
    candidates = list(dict.fromkeys(candidates)) if candidates is not None else selectable_groups(model, layer_types)
    if not candidates:
        raise ValueError(
            f"No candidate groups; the model's selectable groups are: {', '.join(selectable_groups(model, layer_types))}."
        )
    probe = _Probe(model, candidates, template, train_windows, val_windows, collator, loss_fn, batch_size, seed)
    parameters = {group: probe.parameters_of(group) for group in candidates}
    _check_budget(parameters, max_groups, max_parameters)
    base_loss = None
    subset_losses: dict[tuple[str, ...], float] = {}
    if selector == "sensitivity":
        scores = _sensitivity(probe)
        groups = _keep(scores, parameters, keep_fraction, max_groups, max_parameters)
    elif selector == "probe_prune":
        scores, base_loss = _probe_prune(probe, candidates, steps, lr)
        groups = _keep(scores, parameters, keep_fraction, max_groups, max_parameters)
    else:
        subsets = _subsets(candidates, parameters, max_groups, max_parameters)
        if len(subsets) > max_subsets:
            raise ValueError(
                f"The exhaustive search would train {len(subsets)} subsets (more than max_subsets={max_subsets}); "
                f"pass fewer `candidates` (of {', '.join(candidates)}), a `max_groups`, or another selector."
            )
        base_loss = probe.loss()
        for subset in subsets:
            probe.train(subset, steps, lr)
            subset_losses[subset] = probe.loss()
        best = min(subset_losses.values())
        tied = [s for s, loss in subset_losses.items() if loss <= best + tolerance * abs(best)]
        groups = list(min(tied, key=lambda s: sum(parameters[g] for g in s)))
        scores = {group: base_loss - subset_losses[(group,)] for group in candidates if (group,) in subset_losses}
    return GroupSelection(
        groups=groups,
        selector=selector,
        candidates=candidates,
        scores=scores,
        parameters=parameters,
        seconds=time.perf_counter() - start,
        steps=probe.steps,
        batches=probe.batches,
        train_windows=len(train_windows),
        val_windows=None if val_windows is None else len(val_windows),
        base_loss=base_loss,
        subset_losses=subset_losses,
        template=template,
    )
