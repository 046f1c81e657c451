"""Names and modules that moved: the old ones keep answering for one release, with a ``DeprecationWarning``."""

import importlib
import importlib.abc
import importlib.util
import sys
import warnings


__all__ = ["moved_modules", "moved_names"]


def moved_names(module: str, names: dict[str, str]):
    """A module-level ``__getattr__`` (PEP 562) for ``module`` that resolves each of ``names`` (old name ->
    ``package.module.new_name``) where it lives now, warning that the old place goes away in the next release."""

    def __getattr__(name: str):
        if name not in names:
            raise AttributeError(f"module {module!r} has no attribute {name!r}")
        target_module, _, attribute = names[name].rpartition(".")
        warnings.warn(
            f"{module}.{name} moved to {names[name]}; the old name is removed in the next release",
            DeprecationWarning,
            stacklevel=2,
        )
        return getattr(importlib.import_module(target_module), attribute)

    return __getattr__


class _MovedModules(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Imports of a moved module's old path give the module at its new path (the same object, so that attribute
    patches and ``isinstance`` checks agree), with a ``DeprecationWarning``."""

    def __init__(self, moves: dict[str, str]):
        self.moves = moves

    def find_spec(self, fullname, path=None, target=None):
        if fullname not in self.moves:
            return None
        return importlib.util.spec_from_loader(fullname, self)

    def create_module(self, spec):
        warnings.warn(
            f"module {spec.name} moved to {self.moves[spec.name]}; the old path is removed in the next release",
            DeprecationWarning,
            stacklevel=2,
        )
        module = importlib.import_module(self.moves[spec.name])
        self._original = module.__spec__, module.__loader__
        return module

    def exec_module(self, module):
        module.__spec__, module.__loader__ = self._original  # the import system set the old path's; restore


def moved_modules(moves: dict[str, str]) -> None:
    """Keep the old module paths of ``moves`` (old -> new, absolute) importable for one release."""
    sys.meta_path.append(_MovedModules(moves))
