"""`peft-motion prepare {sdd,ind,l5}` and `peft-motion synth`: the data commands of the CLI.

`prepare` reads a dataset in its original layout, writes the window cache and prints the number of
windows per scene and label; `synth` writes a synthetic style-shift world. The readers are imported
only when their command runs.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections import Counter
from functools import partial
from pathlib import Path


def add_data_commands(subparsers) -> None:
    """Add `prepare` (one sub-command per reader of :data:`PREPARE_COMMANDS`) and `synth` to the `peft-motion`
    sub-command parsers."""
    prepare = subparsers.add_parser("prepare", help="Preprocess a dataset: cache its windows and print counts.")
    datasets = prepare.add_subparsers(dest="dataset", required=True)
    for add_prepare in PREPARE_COMMANDS.values():
        add_prepare(datasets)
    synth = subparsers.add_parser("synth", help="Write a synthetic style-shift world (SDD and inD formats).")
    synth.add_argument("--out", required=True, type=Path, help="output folder")
    synth.add_argument("--seed", type=int, default=0, help="random seed of the world")
    synth.add_argument(
        "--world",
        default="demo",
        help="which world (peft_motion.data.synthetic.WORLDS): demo (make demo's), shared_street (the demo world "
        "plus a street scene where pedestrians walk in the lanes)",
    )
    synth.set_defaults(handler=_synth)


def add_window_prepare(datasets, name: str, title: str, label_keyword: str = "labels") -> None:
    """`prepare <name>` for the trajectory reader ``peft_motion.data.<name>`` (windows per scene and label);
    ``label_keyword`` is what its ``load_windows`` calls the agent types."""
    parser = datasets.add_parser(name, help=f"{title}: windows per scene and label.")
    parser.add_argument("--root", required=True, type=Path, help="dataset folder (see DATASETS.md)")
    parser.add_argument("--term", choices=("short", "long"), default="short", help="8+12 (short) or 5+30 (long)")
    parser.add_argument("--scenes", nargs="+", default=None, help="scene ids or names (default: all)")
    parser.add_argument("--labels", nargs="+", default=None, help="agent classes, e.g. Biker / bicycle (default: all)")
    parser.add_argument("--cache-dir", default="auto", help="cache folder ('auto': $PEFT_MOTION_CACHE or ~/.cache)")
    parser.set_defaults(handler=_prepare_windows, label_keyword=label_keyword)


def add_l5_prepare(datasets) -> None:
    """`prepare l5`: scenes, frames, agents and the route split of an l5kit zarr."""
    l5 = datasets.add_parser("l5", help="Lyft Level 5 zarr: scenes, frames, agents and the route split.")
    l5.add_argument("--root", required=True, type=Path, help="an l5kit zarr folder, e.g. scenes/train.zarr")
    l5.set_defaults(handler=_prepare_l5)


def _prepare_windows(args: argparse.Namespace) -> int:
    reader = importlib.import_module(f"peft_motion.data.{args.dataset}")
    preset = dict(getattr(reader, "LONG_TERM" if args.term == "long" else "SHORT_TERM"))
    cache_dir = None if args.cache_dir in ("none", "") else args.cache_dir
    windows = reader.load_windows(
        args.root,
        scenes=args.scenes,
        cache_dir=cache_dir,
        show_progress=True,
        **{args.label_keyword: args.labels},
        **preset,
    )
    print(format_counts(windows.counts()))
    where = "no cache" if cache_dir is None else f"cache: {args.cache_dir}"
    print(
        f"{len(windows)} windows of {windows.window} positions (obs {windows.obs_len}, step {windows.step}); {where}"
    )
    return 0


def _prepare_l5(args: argparse.Namespace) -> int:
    from peft_motion.data import l5

    data = l5.open_zarr(args.root)
    routes = Counter(l5.scene_route_labels(args.root).tolist())
    print(f"{args.root}: {len(data.scenes)} scenes, {len(data.frames)} frames, {len(data.agents)} agents")
    print("route split (min ego y < -1350 m = lower): " + ", ".join(f"{k} {v}" for k, v in sorted(routes.items())))
    return 0


PREPARE_COMMANDS = {
    "sdd": partial(add_window_prepare, name="sdd", title="Stanford Drone Dataset"),
    "ind": partial(add_window_prepare, name="ind", title="inD (levelXdata)", label_keyword="classes"),
    "l5": add_l5_prepare,
}
"""Reader name -> the function that adds its `prepare` sub-command. A new reader in ``peft_motion.data`` adds its
entry here; inD's ``load_windows`` calls the agent types ``classes``."""


def _synth(args: argparse.Namespace) -> int:
    from peft_motion.data import synthetic

    if args.world not in synthetic.WORLDS:
        print(
            f"peft-motion synth: error: --world: expected one of {sorted(synthetic.WORLDS)}, got {args.world!r}",
            file=sys.stderr,
        )
        return 2
    try:
        roots = synthetic.write_world(args.out, seed=args.seed, config=synthetic.WORLDS[args.world])
    except FileExistsError as error:
        print(f"peft-motion synth: error: {error}", file=sys.stderr)
        return 2
    print(f"Synthetic world {args.world!r} (seed {args.seed}) written to {args.out}")
    for name, root in roots.items():
        print(f"  {name}: {root}  (peft-motion prepare {name} --root {root})")
    return 0


def format_counts(counts: dict[tuple[str, str], int]) -> str:
    """A scene × label table of window counts, with totals."""
    scenes = sorted({scene for scene, _ in counts})
    labels = sorted({label for _, label in counts})
    header = ["scene", *labels, "total"]
    rows = [
        [scene, *(counts.get((scene, label), 0) for label in labels), sum(counts.get((scene, lb), 0) for lb in labels)]
        for scene in scenes
    ]
    rows.append(["total", *(sum(r[i + 1] for r in rows) for i in range(len(labels))), sum(counts.values())])
    widths = [max(len(str(row[i])) for row in [header, *rows]) for i in range(len(header))]
    lines = [
        "  ".join(str(v).ljust(w) if i == 0 else str(v).rjust(w) for i, (v, w) in enumerate(zip(row, widths)))
        for row in [header, *rows]
    ]
    return "\n".join(lines)
