"""What the package prints: transformers' progress bars only when asked for, and warnings at the user's line."""

import contextlib
import os
import sys
import warnings


__all__ = ["progress_bars", "warn"]

_LIBRARIES = ("peft_motion", "transformers", "peft", "accelerate", "torch", "huggingface_hub", "contextlib")


@contextlib.contextmanager
def progress_bars(enabled: bool):
    """Inside the block, transformers' and huggingface_hub's progress bars ("Loading weights", "Writing model
    shards", downloads) are off unless ``enabled``; their earlier state is restored after it."""
    from transformers.utils import logging

    if enabled or not logging.is_progress_bar_enabled():
        yield
        return
    logging.disable_progress_bar()
    try:
        yield
    finally:
        logging.enable_progress_bar()


def _library_folders() -> tuple[str, ...]:
    folders = []
    for name in _LIBRARIES:
        module = sys.modules.get(name)
        path = getattr(module, "__file__", None)
        if path:
            folders.append(path if name == "contextlib" else os.path.dirname(path) + os.sep)
    return tuple(folders)


def warn(message: str, category: type[Warning] = UserWarning) -> None:
    """``warnings.warn`` attributed to the first caller outside this package and the libraries it runs in
    (transformers, PEFT, accelerate, torch): the user's line, however deep the call that warns."""
    folders = _library_folders()
    frame, level = sys._getframe(1), 1
    while frame is not None and frame.f_code.co_filename.startswith(folders):
        frame, level = frame.f_back, level + 1
    warnings.warn(message, category, stacklevel=level + 1)
