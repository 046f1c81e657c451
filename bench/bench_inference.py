"""Y-Net inference (``predict``: encode, sample K goals, decode K trajectories) against per-goal fp32 decoding.

The baseline is the authors' inference loop, timed in the same run: every one of the K goals decodes its
trajectory from the concatenation of the encoder features and the goal's maps, in fp32, with the plain ops.
``predict`` computes what does not depend on the goal once (the encoder features and, per trajectory-decoder
level, the part of the first conv that sees only them) and runs the convolutions under ``--precisions`` (bf16 = the
package's CPU autocast), with the sums and ReLUs as fused post-ops of the convolutions (``predict <precision>``)
and without (``plain ops``, :func:`peft_motion.models.ynet.fused.plain_ops`).
Rows: seconds per call (median of ``--repeats`` after one warm-up each, variants interleaved) and the speed-up
over the baseline (target: bf16 ``predict`` at least 2.5x faster). Everything runs inside
``peft_motion.memory.keep_freed_memory``, as ``MotionTrainer.predict`` does; ``--malloc glibc`` keeps glibc's
defaults instead.

    python bench/bench_inference.py [--size 416x512] [--batch 10] [--goals 20] [--ttst] [--repeats 3]
        [--precisions fp32 bf16] [--layout channels_last] [--threads N] [--malloc kept|glibc]

Wall-clock medians; run it on a quiet machine.
"""

from __future__ import annotations

import argparse
import contextlib
import statistics
import time

import torch

from peft_motion import YNet, YNetConfig
from peft_motion.memory import keep_freed_memory
from peft_motion.models.ynet.fused import plain_ops
from peft_motion.models.ynet.sampling import sample_waypoints, softargmax


SPEEDUP_TARGET = 2.5  # bf16 predict against per-goal fp32 decoding


def per_goal_fp32(model: YNet, scene, observed_maps, num_goals: int, generator: torch.Generator) -> torch.Tensor:
    """The authors' loop: sample the goals, then decode each from ``cat(features, maps)`` again, in fp32."""
    features = model.encode(scene, observed_maps)
    goal_logits = model.goal_decoder(features)
    waypoints = sample_waypoints(goal_logits[:, model.config.waypoints], model.config, num_goals, None, generator)
    return torch.stack(
        [softargmax(model.decode_trajectories(features, waypoints[:, k])) for k in range(waypoints.shape[1])], dim=1
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--size", default="416x512", help="HxW, multiples of 32")
    parser.add_argument("--batch", type=int, default=10)
    parser.add_argument("--goals", type=int, default=20)
    parser.add_argument("--ttst", action="store_true", help="sample goals by TTST (10,000 samples, k-means)")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--precisions", nargs="+", choices=("fp32", "bf16"), default=["fp32", "bf16"])
    parser.add_argument("--layout", choices=("contiguous", "channels_last"), default="channels_last")
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--malloc", choices=("kept", "glibc"), default="kept", help="keep_freed_memory, or not")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    height, width = (int(v) for v in args.size.split("x"))
    torch.manual_seed(0)
    config = YNetConfig.from_preset("sdd_shortterm", use_ttst=args.ttst)
    model = YNet(config).eval()
    if args.layout == "channels_last":
        model = model.to(memory_format=torch.channels_last)
    scene = torch.rand(1, config.semantic_classes, height, width)
    observed_maps = torch.rand(args.batch, config.obs_len, height, width) * 2

    # name -> (precision, fused): None for the baseline; "plain ops" rows show what the fused post-ops add
    variants = {"per-goal fp32": None}
    for precision in args.precisions:
        variants |= {f"predict {precision} plain ops": (precision, False), f"predict {precision}": (precision, True)}

    def run(name: str) -> None:
        generator = torch.Generator().manual_seed(0)
        with torch.no_grad():
            if variants[name] is None:
                with plain_ops():
                    per_goal_fp32(model, scene, observed_maps, args.goals, generator)
                return
            precision, fused = variants[name]
            with contextlib.nullcontext() if fused else plain_ops():
                model.predict(scene, observed_maps, num_goals=args.goals, generator=generator, precision=precision)

    times = {name: [] for name in variants}
    with keep_freed_memory(args.malloc == "kept"):
        for name in variants:  # warm-up
            run(name)
        for _ in range(args.repeats):
            for name in variants:
                start = time.perf_counter()
                run(name)
                times[name].append(time.perf_counter() - start)
    print(
        f"threads {torch.get_num_threads()}, {args.layout}, canvas {height}x{width}, batch {args.batch}, "
        f"{args.goals} goals{' (TTST)' if args.ttst else ''}, {args.repeats} repeats, malloc {args.malloc}"
    )
    baseline = statistics.median(times["per-goal fp32"])
    print(f"{'variant':<26} {'median s':>9} {'best s':>8} {'speed-up':>9}")
    for name in variants:
        median = statistics.median(times[name])
        print(f"{name:<26} {median:9.2f} {min(times[name]):8.2f} {baseline / median:8.2f}x")
    if "bf16" in args.precisions:
        print(
            f"bf16 predict vs per-goal fp32: {baseline / statistics.median(times['predict bf16']):.2f}x "
            f"(target >= {SPEEDUP_TARGET:.1f}x)"
        )


if __name__ == "__main__":
    main()
