"""Names that moved: a module keeps answering for them for one release, with a ``DeprecationWarning``."""

import importlib
import warnings


__all__ = ["moved_names"]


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
