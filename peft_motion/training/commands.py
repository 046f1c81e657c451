"""``peft-motion pretrain | adapt | evaluate | visualize | benchmark | demo``: the training commands of the CLI.

Each command loads and validates an experiment YAML (``peft_motion.training.schema.config``), builds its data,
calls the library and prints where the results went. The heavy imports happen when a command runs.
"""

import argparse
import json
import sys
import time
from pathlib import Path


CHECKPOINT_HELP = "a saved model or adapter folder, a model-zoo name, or an authors' checkpoint file"


def add_training_commands(subparsers) -> None:
    """Add the training commands to the ``peft-motion`` sub-command parsers."""
    pretrain = subparsers.add_parser("pretrain", help="Pretrain the forecaster on the source domain.")
    _add_config(pretrain)
    pretrain.add_argument(
        "--augment",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="the paper's x8 rotation/flip augmentation (default: the config's)",
    )
    pretrain.add_argument("--epochs", type=int, default=None, help="override pretrain.epochs")
    pretrain.set_defaults(handler=_pretrain)

    adapt = subparsers.add_parser("adapt", help="Adapt the pretrained model to N_target target windows.")
    _add_config(adapt)
    adapt.add_argument("--method", required=True, help="a method of adapt.methods (e.g. mosa, full, encoder)")
    adapt.add_argument("--r", type=int, default=None, help="MoSA rank (overrides the config)")
    adapt.add_argument("--groups", default=None, help="module groups, e.g. agent or S+F (overrides the config)")
    adapt.add_argument("--n-target", type=int, required=True, help="number of target training windows")
    adapt.add_argument("--seed", type=int, default=1)
    adapt.add_argument("--lr", type=float, default=None, help="learning rate (default: the method's in the config)")
    adapt.add_argument("--epochs", type=float, default=None, help="override adapt.epochs")
    adapt.add_argument("--max-steps", type=int, default=None, help="override adapt.max_steps (stops before epochs)")
    adapt.add_argument(
        "--checkpoint",
        type=Path,
        default=None,
        help="pretrained model: a folder, a model-zoo name, or an authors' checkpoint file (default: the config's)",
    )
    adapt.set_defaults(handler=_adapt)

    evaluate = subparsers.add_parser("evaluate", help="Top-K ADE/FDE of a saved model or adapter.")
    _add_config(evaluate)
    evaluate.add_argument("--checkpoint", type=Path, required=True, help=CHECKPOINT_HELP)
    evaluate.add_argument(
        "--split", choices=("target_test", "target_val", "source_test", "source_val"), default="target_test"
    )
    evaluate.add_argument("--seed", type=int, default=1)
    evaluate.add_argument(
        "--ttst",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="Y-Net's test-time sampling trick on or off (default: the checkpoint's config)",
    )
    evaluate.add_argument(
        "--out",
        type=Path,
        default=None,
        help="results JSON (default: evaluate/<checkpoint path>/<split>[_ttst]_<precision>_r<rounds>[_first<N>].json)",
    )
    evaluate.add_argument("--rounds", type=int, default=None, help="sampling rounds (default: evaluation.num_rounds)")
    evaluate.add_argument("--precision", choices=("fp32", "bf16", "auto"), default=None, help="override precision")
    evaluate.add_argument("--max-windows", type=int, default=None, help="evaluate the split's first N windows only")
    evaluate.add_argument(
        "--closed-loop",
        action="store_true",
        help="Level 5: unroll the planner over the test scenes (data.test.closed_loop settings) instead",
    )
    evaluate.add_argument("--start-frame", type=int, default=None, help="closed loop: scene-relative first frame")
    evaluate.add_argument("--num-steps", type=int, default=None, help="closed loop: planner steps per scene")
    evaluate.add_argument("--max-scenes", type=int, default=None, help="closed loop: the first N test scenes only")
    evaluate.set_defaults(handler=_evaluate)

    visualize = subparsers.add_parser(
        "visualize", help="Plot a model or adapter against the base: forecasts and the goal-heatmap difference."
    )
    _add_config(visualize)
    visualize.add_argument("--checkpoint", type=Path, required=True, help=CHECKPOINT_HELP)
    visualize.add_argument(
        "--base", type=Path, default=None, help="the base model, as --checkpoint (default: the config's pretrained)"
    )
    visualize.add_argument(
        "--split", choices=("target_test", "target_val", "source_test", "source_val"), default="target_test"
    )
    visualize.add_argument(
        "--windows", type=int, default=None, help="how many windows (default: evaluation.plot_scenes)"
    )
    visualize.add_argument("--seed", type=int, default=1, help="seed of the goal sampling")
    visualize.add_argument(
        "--attention",
        choices=("ego", "cls"),
        default=None,
        help="Level 5: the last ViT block's attention from the ego's patch (or CLS) over the raster, base vs model",
    )
    visualize.add_argument(
        "--out",
        type=Path,
        default=None,
        help="PNG (default: <output_dir>/plots/<checkpoint path>.png, and _goal_change)",
    )
    visualize.set_defaults(handler=_visualize)

    benchmark = subparsers.add_parser("benchmark", help="Methods x N_target x seeds -> results.jsonl and tables.")
    _add_config(benchmark)
    benchmark.add_argument("--no-resume", dest="resume", action="store_false", help="rerun runs already logged")
    benchmark.add_argument(
        "--seeds",
        type=int,
        nargs="+",
        default=None,
        help="run and tabulate only these seeds (default: adapt.seeds); a later run with more seeds reuses these runs",
    )
    benchmark.add_argument(
        "--shard",
        type=_shard,
        default=None,
        metavar="K/N",
        help="run only the K-th of N fixed parts of the plan, logging to results.shard-K-of-N.jsonl (no tables); "
        "shards run side by side on one output folder (e.g. a job array); a plain run afterwards merges them",
    )
    benchmark.add_argument(
        "--tabulate-only",
        action="store_true",
        help="run nothing: write the table from results.jsonl and every shard's log",
    )
    benchmark.add_argument(
        "--revalidate",
        action="store_true",
        help="train nothing: re-read the validation error of every logged run's kept model with fresh goal draws "
        "(revalidation.jsonl, resumable) and write validation_table.md/.csv, where settings are compared",
    )
    benchmark.add_argument(
        "--methods",
        nargs="+",
        default=None,
        help="run and tabulate only these methods of adapt.methods (default: all); a later run with more reuses these",
    )
    benchmark.set_defaults(handler=_benchmark)

    demo = subparsers.add_parser("demo", help="The whole protocol on the embedded synthetic world (CPU-sized).")
    demo.add_argument("--config", type=Path, default=Path("experiments/demo.yaml"), help="the demo experiment YAML")
    demo.add_argument("--output-dir", type=Path, default=None, help="override output_dir")
    demo.add_argument(
        "--no-check",
        dest="check",
        action="store_false",
        help="do not compare the table with the documented numbers (demo_reference_<precision>.json beside the config)",
    )
    demo.set_defaults(handler=_demo)


def _shard(text: str) -> tuple[int, int]:
    """``K/N`` -> ``(K, N)`` with 1 <= K <= N."""
    k, separator, n = text.partition("/")
    if not (separator and k.isdigit() and n.isdigit() and 1 <= int(k) <= int(n)):
        raise argparse.ArgumentTypeError(f"expected K/N with 1 <= K <= N (e.g. 2/4), got {text!r}")
    return int(k), int(n)


def _add_config(parser) -> None:
    parser.add_argument("config", type=Path, help="experiment YAML (see experiments/)")
    parser.add_argument("--output-dir", type=Path, default=None, help="override output_dir")
    parser.add_argument(
        "--set",
        dest="settings",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="override one config field, dotted, with a YAML value (e.g. data.n_target_rule=random, precision=fp32, "
        "adapt.methods.mosa.learning_rate=1e-3); repeatable, applied before validation",
    )


def _load(args, **overrides):
    from peft_motion.training.schema.config import check_output_dir, load_experiment_config, parse_setting

    for setting in getattr(args, "settings", ()):
        overrides = parse_setting(setting, overrides)
    config = load_experiment_config(args.config, overrides=overrides)
    if args.output_dir is not None:
        config.output_dir = args.output_dir
    check_output_dir(config)
    # Relative paths in the YAML resolve against the working directory: say where the data is read from.
    print(f"peft-motion {args.command}: data root {config.data_root}", file=sys.stderr)
    if config.torch_threads:
        import torch

        torch.set_num_threads(config.torch_threads)
    return config


def _given(**options) -> dict:
    """The options given on the command line (not None): config overrides."""
    return {key: value for key, value in options.items() if value is not None}


def _data(config):
    from peft_motion.training.benchmark.experiment import model_config
    from peft_motion.training.datasets.windows import build_experiment_data

    return build_experiment_data(config, model_config(config))


def _pretrain(args) -> int:
    from peft_motion.training.benchmark.experiment import pretrain

    config = _load(args, pretrain=_given(augment=args.augment, epochs=args.epochs))
    final = pretrain(config, _data(config))
    print(f"Pretrained model: {final}")
    return 0


def _adapt(args) -> int:
    from dataclasses import replace

    from peft_motion.training.benchmark.experiment import adapt, load_model, pretrained_checkpoint, resolve_checkpoint
    from peft_motion.training.schema.config import ConfigError, normalise_groups

    config = _load(args, adapt=_given(epochs=args.epochs, max_steps=args.max_steps))
    spec = config.method(args.method)
    options = dict(spec.options)
    if args.r is not None:
        options["r"] = args.r
    if args.groups is not None:
        options["groups"] = normalise_groups(args.groups, config.path, "--groups", config.model.type)
    spec = replace(spec, options=options, learning_rate=args.lr or spec.learning_rate)
    config.adapt.n_target = (args.n_target,)
    pretrained = resolve_checkpoint(args.checkpoint) if args.checkpoint else pretrained_checkpoint(config)
    if not (Path(pretrained).is_file() or (Path(pretrained) / "config.json").is_file()):
        raise ConfigError(f"{pretrained}: no pretrained model there; run `peft-motion pretrain {args.config}` first")
    load_model(config, pretrained)  # fails early when the checkpoint does not fit the model
    data = _data(config)
    run_dir = config.output_dir / "adapt" / spec.name / f"n{args.n_target}" / f"seed{args.seed}"
    result = adapt(config, data, spec, args.n_target, args.seed, run_dir, Path(pretrained).resolve())
    results = run_dir / "results.json"
    results.write_text(json.dumps(result.record(), indent=2, sort_keys=True))
    print(json.dumps(result.metrics, indent=2))
    print(f"Adapted model: {result.model_dir}\nResults: {results}")
    return 0


def _evaluate(args) -> int:
    from peft_motion.data.cache import save_json
    from peft_motion.training.benchmark.experiment import (
        evaluate,
        evaluation_trainer,
        load_model,
        resolve_checkpoint,
        with_ttst,
    )
    from peft_motion.training.schema.config import ConfigError

    config = _load(args)
    if args.precision:
        config.precision = args.precision
    if args.closed_loop:
        return _evaluate_closed_loop(args, config)
    if args.rounds is not None:
        if args.rounds < 1:
            raise ConfigError(f"--rounds must be >= 1, got {args.rounds}")
        config.evaluation.num_rounds = args.rounds
    checkpoint = resolve_checkpoint(args.checkpoint)
    model = load_model(config, checkpoint)
    if args.ttst is not None:
        with_ttst(model, args.ttst)
    data = _data(config)
    dataset = getattr(data, args.split)
    if dataset is None:
        raise ConfigError(f"{args.config}: --split {args.split}: this experiment has no such set (no data.target?)")
    if args.max_windows is not None:
        if args.max_windows < 1:
            raise ConfigError(f"--max-windows must be >= 1, got {args.max_windows}")
        dataset = data.dataset(dataset.indices[: args.max_windows])
    trainer = evaluation_trainer(
        model, config, data.collator, config.output_dir / "evaluate" / ".work", seed=args.seed
    )
    setting = [
        "ttst" if _base_config(model).use_ttst else "",
        trainer.precision,
        f"r{config.evaluation.num_rounds}",
        f"first{args.max_windows}" if args.max_windows else "",
    ]
    out = args.out or _evaluation_path(config, checkpoint, "_".join([args.split, *filter(None, setting)]))
    metrics = evaluate(trainer, dataset, config.evaluation.num_rounds)
    from peft_motion.baselines import constant_velocity_baselines

    baselines = constant_velocity_baselines(data.windows, dataset.indices, config.evaluation.num_samples)
    record = {
        "checkpoint": str(checkpoint),
        "split": args.split,
        "windows": len(dataset.indices),
        "goal_inside_input": 1 - len(dataset.goals_outside_input()) / max(len(dataset.indices), 1),
        "ttst": bool(_base_config(model).use_ttst),
        "precision": trainer.precision,
        "num_rounds": config.evaluation.num_rounds,
        **metrics,
        "baselines": baselines,
    }
    save_json(out, record)
    print(json.dumps(record, indent=2))
    print(f"Results: {out}")
    return 0


def _evaluate_closed_loop(args, config) -> int:
    """``evaluate --closed-loop``: the aggregate and per-scene rows as JSON, the table as Markdown beside it."""
    from peft_motion.data.cache import save_json
    from peft_motion.training.benchmark.experiment import load_model
    from peft_motion.training.datasets.closed_loop_metrics import aggregate_closed_loop, closed_loop_table
    from peft_motion.training.datasets.level5 import closed_loop_settings
    from peft_motion.training.schema.config import ConfigError
    from peft_motion.training.schema.registry import DATASETS, dataset_entry

    if not dataset_entry(config.data.dataset).closed_loop:
        closed_loop = [name for name, entry in DATASETS.items() if entry.closed_loop]
        raise ConfigError(
            f"{args.config}: --closed-loop is an evaluation of datasets {closed_loop}, not {config.data.dataset}"
        )
    model = load_model(config, args.checkpoint)
    data = _data(config)
    overrides = {"start_frame": args.start_frame, "num_steps": args.num_steps, "max_scenes": args.max_scenes}
    data.closed_loop = closed_loop_settings(data.closed_loop, {k: v for k, v in overrides.items() if v is not None})
    rows = data.closed_loop_rows(model)
    out = args.out or _evaluation_path(config, args.checkpoint, "closed_loop")
    record = {
        "checkpoint": str(args.checkpoint),
        "precision": config.precision,
        "settings": data.closed_loop,
        **aggregate_closed_loop(rows),
    }
    save_json(out, {**record, "scenes_table": rows})
    table = out.with_suffix(".md")
    table.write_text(closed_loop_table(rows) + "\n")
    print(json.dumps(record, indent=2))
    print(f"Results: {out}\nTable: {table}")
    return 0


def _base_config(model):
    return getattr(model, "get_base_model", lambda: model)().config


def _evaluation_path(config, checkpoint: Path, name: str, folder: str = "evaluate") -> Path:
    """``<output_dir>/<folder>/<checkpoint path, '/' → '__'>/<name>.json``: one file per model and setting."""
    try:
        where = checkpoint.resolve().relative_to(Path.cwd().resolve())
    except ValueError:
        where = checkpoint.resolve()
    slug = "__".join(part for part in where.parts if part not in ("/", ".."))
    return config.output_dir / folder / slug / f"{name}.json"


def run_label(checkpoint: Path) -> str:
    """What a model folder holds, for figure titles: ``<method>, N=<n>, seed <s>`` for a run's
    ``.../<method>/n<N>/seed<S>[/model]``, else the folder's name (its parent's for a folder named ``model``)."""
    import re

    folder = checkpoint.parent if checkpoint.name == "model" else checkpoint
    method, n_target, seed = ("", "", "", *folder.parts)[-3:]
    if method and re.fullmatch(r"n\d+", n_target) and re.fullmatch(r"seed\d+", seed):
        return f"{method}, N={n_target[1:]}, seed {seed[4:]}"
    return folder.name


def _visualize(args) -> int:
    from peft_motion.training.benchmark.experiment import resolve_checkpoint
    from peft_motion.training.benchmark.protocol import plot_adaptation
    from peft_motion.training.schema.config import ConfigError

    config = _load(args)
    checkpoint = resolve_checkpoint(args.checkpoint)
    if checkpoint.is_dir() and not any(
        (checkpoint / name).is_file() for name in ("config.json", "adapter_config.json")
    ):
        raise ConfigError(f"{checkpoint} is not a saved model or adapter folder (no config.json)")
    if args.windows is not None and args.windows < 1:
        raise ConfigError(f"--windows must be >= 1, got {args.windows}")
    if args.attention:
        return _visualize_attention(args, config, checkpoint)
    out = args.out or _evaluation_path(config, checkpoint, args.split, folder="plots").with_suffix(".png")
    paths = plot_adaptation(
        config,
        _data(config),
        checkpoint,
        out,
        label=run_label(checkpoint),
        seed=args.seed,
        base_dir=resolve_checkpoint(args.base) if args.base else None,
        split=args.split,
        count=args.windows,
    )
    print("Plots: " + ", ".join(str(p) for p in paths))
    return 0


def _visualize_attention(args, config, checkpoint: Path) -> int:
    """``visualize --attention``: per sample of the split, the base's and the model's map side by side (PNG)."""
    import matplotlib.pyplot as plt

    from peft_motion.models.vit_attention import ego_pixel, last_block_attention, plot_attention
    from peft_motion.training.benchmark.experiment import load_model, pretrained_checkpoint
    from peft_motion.training.schema.config import ConfigError
    from peft_motion.training.schema.registry import MODEL_TYPES, model_entry
    from peft_motion.viz import save_figure

    if not model_entry(config.model.type).attention_maps:
        planners = [name for name, entry in MODEL_TYPES.items() if entry.attention_maps]
        raise ConfigError(f"--attention draws the attention maps of model types {planners}, not {config.model.type}")
    data = _data(config)
    dataset = getattr(data, args.split)
    models = {"base": load_model(config, args.base or pretrained_checkpoint(config))}
    label = run_label(checkpoint)
    models[label] = load_model(config, checkpoint)
    raster = dataset.rasters
    query = "cls" if args.attention == "cls" else ego_pixel(raster.raster_size, raster.ego_center)
    out = args.out or _evaluation_path(config, checkpoint, f"{args.split}_attention", "plots").with_suffix(".png")
    out.parent.mkdir(parents=True, exist_ok=True)
    paths = []
    for index in range(min(args.windows or 1, len(dataset))):
        image = dataset[index]["image"]
        maps = {label: last_block_attention(model, image[None], query)[0] for label, model in models.items()}
        figure = plot_attention(image, maps, ego_pixel(raster.raster_size, raster.ego_center))
        path = out if index == 0 else out.with_name(f"{out.stem}_{index}{out.suffix}")
        save_figure(figure, path)
        plt.close(figure)
        paths.append(path)
    print("Plots: " + ", ".join(str(p) for p in paths))
    return 0


def _benchmark(args) -> int:
    from peft_motion.training.benchmark.protocol import run_benchmark

    config = _load(args)
    if args.seeds is not None:
        config.adapt.seeds = tuple(args.seeds)
    if args.methods is not None:
        config.adapt.methods = [config.method(name) for name in args.methods]
    result = run_benchmark(
        config, resume=args.resume, shard=args.shard, tabulate_only=args.tabulate_only, revalidate=args.revalidate
    )
    if args.shard:
        k, n = args.shard
        print(f"Shard {k}/{n}: {result.ran} ran, {result.skipped} already done (of the whole plan)")
        print(f"Results: {config.output_dir / f'results.shard-{k}-of-{n}.jsonl'}")
        print(f"Tables: when every shard is done, `peft-motion benchmark {args.config} --tabulate-only`")
        return 0
    _print_benchmark(result, revalidated=args.revalidate)
    return 0


def _print_benchmark(result, revalidated: bool = False) -> None:
    print(result.markdown)
    if revalidated:
        print(f"Validation re-reads: {result.ran} evaluated, {result.skipped} reused from the log")
    else:
        print(f"Runs: {result.ran} ran, {result.skipped} already done")
    print(f"Results: {result.results}\nTables: {result.table_md}, {result.table_csv}\nPretrained: {result.pretrained}")
    if result.plots:
        print("Plots: " + ", ".join(str(p) for p in result.plots))


def _demo(args) -> int:
    """Run the demo, then check its table against the documented numbers: exit status 1 when a cell is outside."""
    from peft_motion.precision import resolve_precision
    from peft_motion.training.benchmark.demo_check import demo_check
    from peft_motion.training.benchmark.protocol import run_benchmark

    start = time.perf_counter()
    config = _load(args)
    result = run_benchmark(config, _data(config))
    _print_benchmark(result)
    print(f"Demo wall time: {time.perf_counter() - start:.0f} s")
    if not args.check:
        print("demo check: skipped (--no-check)")
        return 0
    lines, passed = demo_check(config.path, resolve_precision(config.precision), result.table_csv)
    print("\n".join(lines))
    return 0 if passed else 1
