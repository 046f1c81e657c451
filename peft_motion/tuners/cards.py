"""Model cards of saved MoSA / PA adapters: what the adapter is, the metrics it reached, and how to load it.

PEFT's ``PeftModel.save_pretrained`` writes a generic card (an empty template; the base model as a local absolute
path). On import, :func:`install_card_hook` wraps ``PeftModel.save_pretrained`` so that each folder holding one of
this package's adapters gets :func:`adapter_card` instead: ``library_name: peft``, the tags ``mosa`` (or
``parallel-adapter``), ``peft_motion`` and ``trajectory-forecasting``, ``base_model`` as a portable name (the zoo entry
or a Hub id; left out for any other local folder), the metrics when the protocol made it, and the lines that load it.
"""

from __future__ import annotations

import json
import re
from pathlib import Path


__all__ = ["METHOD_TAGS", "adapter_card", "install_card_hook", "portable_base_name", "write_adapter_card"]

METHOD_TAGS = {"MOSA": "mosa", "PARALLEL": "parallel-adapter"}
_HUB_ID = re.compile(r"^[A-Za-z0-9][\w.-]*/[\w.-]+$")


def portable_base_name(name_or_path: str | None) -> str | None:
    """A base model name that means the same on another machine: a zoo entry's name, a Hub id, or ``None``."""
    from peft_motion import zoo

    if not name_or_path:
        return None
    path = Path(name_or_path).expanduser()
    if path.exists():
        resolved = path.resolve()
        if resolved.parent == zoo.zoo_dir().resolve() and resolved.name in zoo.list():
            return resolved.name
        return None
    return name_or_path if _HUB_ID.match(name_or_path) or name_or_path in zoo.list() else None


def adapter_card(adapter_config: dict, metrics: dict | None = None, trainable: int | None = None) -> str:
    """The README.md of one adapter folder, from its ``adapter_config.json`` contents."""
    peft_type = str(adapter_config.get("peft_type"))
    method = METHOD_TAGS.get(peft_type, peft_type.lower())
    base = portable_base_name(adapter_config.get("base_model_name_or_path"))
    header = ["---", "library_name: peft", "tags:", f"- {method}", "- peft_motion", "- trajectory-forecasting"]
    if base:
        header.append(f"base_model: {base}")
    header.append("---")
    title = "MoSA (motion style adapter)" if peft_type == "MOSA" else "Parallel adapter (PA baseline)"
    settings = {
        key: adapter_config[key]
        for key in ("r", "mosa_alpha", "groups", "target_modules", "layout", "mosa_dropout")
        if adapter_config.get(key) is not None
    }
    rows = [
        f"| {key} | `{json.dumps(value) if not isinstance(value, str) else value}` |"
        for key, value in settings.items()
    ]
    if trainable is not None:
        rows.append(f"| trainable parameters | {trainable:,} |")
    base_line = (
        f"`{base}` ({'peft_motion model zoo' if '/' not in base else 'Hugging Face Hub'})"
        if base
        else "a local model folder (its path is not recorded here: pass your copy of the base)"
    )
    load_base = (
        f'peft_motion.zoo.load("{base}")'
        if base and "/" not in base
        else f'YNet.from_pretrained("{base or "path/to/base"}")'
    )
    parts = [
        "\n".join(header),
        "",
        f"# {title} for a trajectory forecaster",
        "",
        (
            "A low-rank adapter of a frozen Y-Net / Y-Net-Mod that transfers its motion style, from *Motion Style "
            "Transfer: Modular Low-Rank Adaptation for Deep Motion Forecasting* (Kothari, Li, Liu, Alahi; CoRL 2022), "
            "saved by peft_motion as a PEFT method."
        ),
        "",
        f"Base model: {base_line}.",
        "",
        "| setting | value |",
        "|---|---|",
        *rows,
    ]
    if metrics:
        parts += [
            "",
            "## Metrics",
            "",
            "Measured by the protocol that made this adapter (original pixels, top-K):",
            "",
        ]
        parts += ["| metric | value |", "|---|---|", *[f"| {k} | {v:.3f} |" for k, v in sorted(metrics.items())]]
    parts += [
        "",
        "## How to load",
        "",
        (
            "`import peft_motion` first: it registers the method with PEFT (without it PEFT stops with `KeyError: "
            f"'{peft_type}'`)."
        ),
        "",
        "```python",
        "import peft_motion",
        "from peft import PeftModel",
        "from peft_motion import YNet",
        f'model = PeftModel.from_pretrained({load_base}, "path/to/this/folder")',
        "```",
        "",
        (
            '`AutoPeftModel.from_pretrained(folder, import_allowlist=["peft_motion"])` works too: PEFT imports only '
            "the libraries in its allowlist."
        ),
        "",
    ]
    return "\n".join(parts)


def write_adapter_card(folder, metrics: dict | None = None, trainable: int | None = None) -> Path | None:
    """Write :func:`adapter_card` into ``folder`` (an adapter folder of this package's methods); returns its path."""
    from peft_motion.data.cache import atomic_write

    folder = Path(folder)
    config_file = folder / "adapter_config.json"
    if not config_file.is_file():
        return None
    adapter_config = json.loads(config_file.read_text())
    if str(adapter_config.get("peft_type")) not in METHOD_TAGS:
        return None
    text = adapter_card(adapter_config, metrics=metrics, trainable=trainable)
    return atomic_write(folder / "README.md", lambda handle: handle.write(text.encode()))


def install_card_hook() -> None:
    """Make ``PeftModel.save_pretrained`` write :func:`adapter_card` into the folders of this package's adapters."""
    from peft import PeftModel

    original = PeftModel.save_pretrained
    if getattr(original, "_peft_motion", False):
        return

    def save_pretrained(self, save_directory, *args, is_main_process: bool = True, **kwargs):
        original(self, save_directory, *args, is_main_process=is_main_process, **kwargs)
        if not is_main_process:
            return
        root = Path(save_directory)
        written = []
        for name in self.peft_config:
            folder = root if name == "default" else root / name
            trainable = sum(p.numel() for n, p in self.named_parameters() if f".{name}." in n)
            if write_adapter_card(folder, trainable=trainable or None):
                written.append(name)
        if written and not (root / "adapter_config.json").is_file():  # only sub-folders: the root card indexes them
            index = "# peft_motion adapters\n\n" + "\n".join(f"- [`{n}`]({n}/README.md)" for n in sorted(written))
            (root / "README.md").write_text(index + "\n")

    save_pretrained._peft_motion = True
    save_pretrained.__doc__ = original.__doc__
    PeftModel.save_pretrained = save_pretrained
