"""Y-Net / Y-Net-Mod cost on CPU: forward and forward+backward time, peak memory, samples/s.

For each model and scene size (batch 10 agents of one scene by default, at 416x512 = a whole SDD scene at
resize 0.25, and 256x256), two modes are timed:

- ``forward``: ``model(scene, observed_maps, future)`` under ``torch.no_grad`` (both decoders and the loss);
- ``forward+backward``: the same with gradients, then ``loss.backward()``.

in each memory layout (``contiguous`` NCHW, and ``channels_last``: ``model.to(memory_format=torch.channels_last)``,
what ``MotionTrainer`` does on CPU); ``x first`` is the time against the first layout's for the same case.

Each (model, size, mode) runs in a fresh subprocess so that peak memory is measurable: it is the growth of the
process's peak resident set size (``resource.getrusage(RUSAGE_SELF).ru_maxrss``) from after building the model and
inputs to after the runs, i.e. the extra memory the step needs (activations, gradients, workspace), not the model.
Times are the median of ``--repeats`` runs after one warm-up run.

    python bench/bench_ynet.py [--batch 10] [--sizes 416x512 256x256] [--models ynet ynet_mod] [--repeats 3]
                               [--threads N] [--layouts contiguous channels_last]
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import subprocess
import sys
import time


MODES = ("forward", "forward+backward")
LAYOUTS = ("contiguous", "channels_last")


def _peak_rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # Linux reports KiB


def run_case(
    model_name: str, height: int, width: int, mode: str, layout: str, batch: int, repeats: int, threads: int | None
):
    """Time one (model, size, mode, layout) in this process; returns median seconds and the peak-RSS growth in MiB."""
    import torch

    from peft_motion import YNet, YNetConfig, YNetMod, YNetModConfig

    if threads:
        torch.set_num_threads(threads)
    model_cls, config_cls = {"ynet": (YNet, YNetConfig), "ynet_mod": (YNetMod, YNetModConfig)}[model_name]
    torch.manual_seed(0)
    model = model_cls(config_cls.from_preset("sdd_shortterm"))
    model.to(memory_format=torch.channels_last if layout == "channels_last" else torch.contiguous_format)
    cfg = model.config
    generator = torch.Generator().manual_seed(0)
    scene = torch.rand(1, cfg.semantic_classes, height, width, generator=generator)
    size = torch.tensor([width - 1.0, height - 1.0])
    observed = torch.rand(batch, cfg.obs_len, 2, generator=generator) * size
    future = torch.rand(batch, cfg.pred_len, 2, generator=generator) * size
    observed_maps = model.distance_maps(observed, scene)

    def step():
        if mode == "forward":
            with torch.no_grad():
                model(scene, observed_maps, future)
        else:
            model.zero_grad(set_to_none=True)
            model(scene, observed_maps, future).loss.backward()

    baseline = _peak_rss_mib()
    step()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        step()
        times.append(time.perf_counter() - start)
    return {"seconds": statistics.median(times), "peak_rss_growth_mib": _peak_rss_mib() - baseline}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--batch", type=int, default=10)
    parser.add_argument("--sizes", nargs="+", default=["416x512", "256x256"], help="HxW, multiples of 32")
    parser.add_argument("--models", nargs="+", default=["ynet", "ynet_mod"], choices=["ynet", "ynet_mod"])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=None, help="torch.set_num_threads (default: torch's)")
    parser.add_argument("--layouts", nargs="+", default=list(LAYOUTS), choices=LAYOUTS)
    parser.add_argument("--child", nargs=5, metavar=("MODEL", "H", "W", "MODE", "LAYOUT"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)

    if args.child:
        model_name, height, width, mode, layout = args.child
        result = run_case(model_name, int(height), int(width), mode, layout, args.batch, args.repeats, args.threads)
        print(json.dumps(result))
        return

    import torch

    print(
        f"torch {torch.__version__}, CPU, {args.threads or torch.get_num_threads()} threads, batch {args.batch}, "
        f"median of {args.repeats} after 1 warm-up; memory = peak-RSS growth during the step"
    )
    header = (
        f"{'model':<9} {'size':>8} {'mode':<17} {'layout':<14} {'s/step':>8} {'samples/s':>10} {'peak MiB':>9} "
        f"{'x first':>7}"
    )
    print(header)
    print("-" * len(header))
    for model_name in args.models:
        for size in args.sizes:
            height, width = (int(v) for v in size.lower().split("x"))
            for mode in MODES:
                first_seconds = None
                for layout in args.layouts:
                    command = [sys.executable, __file__, "--child", model_name, str(height), str(width), mode, layout]
                    command += ["--batch", str(args.batch), "--repeats", str(args.repeats)]
                    if args.threads:
                        command += ["--threads", str(args.threads)]
                    result = json.loads(subprocess.run(command, check=True, capture_output=True, text=True).stdout)
                    seconds = result["seconds"]
                    first_seconds = first_seconds or seconds
                    print(
                        f"{model_name:<9} {size:>8} {mode:<17} {layout:<14} {seconds:>8.3f} {args.batch / seconds:>10.2f} "
                        f"{result['peak_rss_growth_mib']:>9.0f} {seconds / first_seconds:>7.2f}",
                        flush=True,
                    )


if __name__ == "__main__":
    main()
