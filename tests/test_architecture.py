"""The package's import structure: data flows one way, so imports point down the layers and never in a circle,
and no module outside the registries branches on a dataset or model-type name (ARCHITECTURE.md, "Layers")."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import peft_motion
from peft_motion.training.schema.registry import DATASETS, MODEL_TYPES


PACKAGE = Path(peft_motion.__file__).parent

LAYERS = (
    ("base", ("errors", "output", "precision", "memory", "metrics", "deprecation", "zoo")),
    ("models", ("models",)),
    ("data", ("data",)),
    ("tasks", ("tasks", "baselines", "viz")),
    ("tuners", ("tuners",)),
    ("adaptation", ("adaptation",)),
    (
        "training leaves",
        (
            "training.schema.registry",
            "training.datasets.closed_loop",
            "training.datasets.closed_loop_metrics",
            "training.benchmark.lock",
            "training.benchmark.provenance",
            "training.benchmark.statistics",
        ),
    ),
    ("schema", ("training.schema",)),
    ("data assembly", ("training.datasets",)),
    ("trainer", ("training.trainer",)),
    ("benchmark", ("training.benchmark",)),
    ("front ends", ("training.commands", "training", "cli", "")),
)
"""Lowest first; a module belongs to the layer of its longest matching prefix (``""`` is the package itself,
``training`` the training package's ``__init__``, which imports its plug-ins so that they register)."""


def _modules() -> dict[str, Path]:
    modules = {}
    for path in PACKAGE.rglob("*.py"):
        parts = path.relative_to(PACKAGE).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        modules[name] = path
    return modules


MODULES = _modules()


def _imported(module: str, node: ast.AST) -> list[str]:
    """The package modules an import statement names (an imported attribute resolves to its module)."""
    if isinstance(node, ast.Import):
        names = [alias.name for alias in node.names]
    else:
        if node.level:
            package = module.split(".") if MODULES[module].name == "__init__.py" else module.split(".")[:-1]
            package = [p for p in package if p]
            base = package[: len(package) - node.level + 1]
            target = ".".join([*base, *([node.module] if node.module else [])])
            target = f"peft_motion.{target}".rstrip(".") if target else "peft_motion"
        else:
            target = node.module
        names = [f"{target}.{alias.name}" for alias in node.names]
    found = []
    for name in names:
        if name != "peft_motion" and not name.startswith("peft_motion."):
            continue
        inner = name.removeprefix("peft_motion").lstrip(".")
        while inner and inner not in MODULES:
            inner = inner.rpartition(".")[0]
        found.append(inner)
    return found


def import_graph() -> dict[str, set[str]]:
    """Module (relative to the package, ``""`` for the package) -> the package modules it imports, at any depth of
    its code (function-level imports included)."""
    graph = {}
    for module, path in MODULES.items():
        targets = set()
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                targets.update(_imported(module, node))
        graph[module] = targets - {module}
    return graph


def layer_of(module: str) -> int:
    matches = [
        (len(prefix), index)
        for index, (_, prefixes) in enumerate(LAYERS)
        for prefix in prefixes
        if module == prefix or (prefix and module.startswith(prefix + "."))
    ]
    assert matches or module == "", f"peft_motion.{module} is in no layer of tests/test_architecture.py"
    return max(matches)[1] if matches else len(LAYERS) - 1


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on_stack, found = {}, {}, [], set(), []

    def visit(node):
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for target in graph.get(node, ()):
            if target not in index:
                visit(target)
                low[node] = min(low[node], low[target])
            elif target in on_stack:
                low[node] = min(low[node], index[target])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == node:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return found


def test_no_import_circle():
    assert _cycles(import_graph()) == []


def test_imports_point_down_the_layers():
    upward = [
        f"peft_motion.{module} ({LAYERS[layer_of(module)][0]}) imports peft_motion.{target} "
        f"({LAYERS[layer_of(target)][0]})"
        for module, targets in import_graph().items()
        for target in sorted(targets)
        if layer_of(target) > layer_of(module)
    ]
    assert upward == []


def test_the_checks_can_fail():
    """A circle and an upward import are found in a graph that has them."""
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert layer_of("training.trainer") > layer_of("tuners.mosa.selection")
    assert layer_of("training.schema.config") > layer_of("training.schema.registry")
    assert layer_of("models.ynet.official") == layer_of("models")


def _registered_names() -> set[str]:
    return set(DATASETS) | set(MODEL_TYPES)


def _constants(operand: ast.AST) -> list:
    elements = operand.elts if isinstance(operand, (ast.Tuple, ast.List, ast.Set)) else [operand]
    return [e.value for e in elements if isinstance(e, ast.Constant) and isinstance(e.value, str)]


def _names_dataset_or_model_type(operand: ast.AST) -> bool:
    return isinstance(operand, ast.Attribute) and (
        operand.attr == "dataset"
        or (operand.attr == "type" and isinstance(operand.value, ast.Attribute) and operand.value.attr == "model")
    )


def _branch_on_name(node: ast.Compare, names: set[str]) -> bool:
    """``x == "l5"``, ``x in ("ind", "sdd")``, ``config.data.dataset != "…"``, ``config.model.type == "…"``; a
    lookup in a registry (``config.data.dataset in DATASETS``) is no branch."""
    operands = [node.left, *node.comparators]
    constants = [value for operand in operands for value in _constants(operand)]
    return bool(set(constants) & names) or (bool(constants) and any(map(_names_dataset_or_model_type, operands)))


def branches_on_names(source: str, names: set[str]) -> list[int]:
    return [
        node.lineno
        for node in ast.walk(ast.parse(source))
        if isinstance(node, ast.Compare) and _branch_on_name(node, names)
    ]


def test_no_dataset_or_model_type_branches_outside_the_registries():
    names = _registered_names()
    found = [
        f"{path.relative_to(PACKAGE.parent)}:{line}"
        for module, path in MODULES.items()
        for line in branches_on_names(path.read_text(), names)
    ]
    assert found == []


@pytest.mark.parametrize(
    ("source", "expected"),
    [
        ('if config.data.dataset == "l5":\n    pass\n', [1]),
        ('x = name in ("ind", "sdd")\n', [1]),
        ('if config.model.type != "resnet":\n    pass\n', [1]),
        ("if config.data.dataset not in DATASETS:\n    pass\n", []),
        ('if device.type == "cpu":\n    pass\n', []),
    ],
)
def test_the_branch_finder_can_fail(source, expected):
    assert branches_on_names(source, _registered_names()) == expected
