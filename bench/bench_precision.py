"""Training-step cost in fp32 and bf16 (CPU autocast on AMX) in one run, with the machine's matmul peak beside it.

For every (model, method, canvas, layout) case, a training step (forward + backward + Adam, batch 10 agents of one
scene, the package's ``peft_motion.precision.autocast`` around the forward) is timed in four variants, in turn in
every round so that all see the same machine state:

- ``fp32`` and ``bf16``, inside ``peft_motion.memory.keep_freed_memory`` as ``MotionTrainer`` trains;
- ``bf16 plain``: bf16 with the fused ops off (``plain_ops``: the conv + ReLU and BCE fusions of
  ``peft_motion/models/ynet/fused.py``);
- ``bf16 glibc``: bf16 with glibc's malloc defaults, each large tensor a fresh mmap. It is timed first in a round,
  and one untimed fp32 step after it grows the kept heap back before the others.

The report gives seconds per step, samples per second, the ``bf16 / fp32`` speed-up, what the fusion gives in bf16
(``fused x``) and what the kept heap gives (``heap x``), the step's FLOPs (``torch.utils.flop_counter``, counted once
per case) as achieved GFLOP/s, and that as a fraction of the matmul peak of the same precision (``--gemm`` square
matrices). The peak is measured at the start and again in every round of every case, and the table is printed at the
end against the best peak of the whole run, so that a moment when the shared machine was slow cannot inflate the
shares. ``128x128`` is the TrajNet pretraining crop; ``256x256`` and ``416x512`` (a whole SDD scene at resize 0.25)
the adaptation canvases.

A second table says where the bf16 step's time goes. One more bf16 step runs under a clock on every op: ``conv s``
is its time in convolutions (forward, backward, oneDNN's fused conv + post-ops), ``ceil %pk`` the share of the bf16
peak the step would reach if nothing but its convolutions took time (oneDNN's kernels at these shapes bound it),
``rest s`` its time in every other op and ``rest GB/s`` the bytes those ops name (their tensor arguments and outputs;
views are free) per second of it, beside ``copy GB/s``, the best rate of a large tensor copy measured like the peak
(read + write). ``35% rest s`` is what the rest may take for the median bf16 step to reach 35 % of the bf16 peak
with everything else as it is: ``rest s`` less the step's distance to that target (negative: out of reach even with
no other op).

    python bench/bench_precision.py [--models ynet ynet_mod] [--methods full mosa] [--sizes 128x128 256x256 416x512]
        [--layouts channels_last] [--batch 10] [--repeats 3] [--threads N] [--gemm 2048]

Wall-clock medians after one warm-up round; run it on a quiet machine. Each case prints a progress line to stderr.
"""

from __future__ import annotations

import argparse
import contextlib
import statistics
import sys
import time

import torch
from peft import get_peft_model
from torch.utils._python_dispatch import TorchDispatchMode
from torch.utils.flop_counter import FlopCounterMode

from peft_motion import MoSAConfig, YNet, YNetConfig, YNetMod, YNetModConfig
from peft_motion.memory import keep_freed_memory
from peft_motion.models.ynet.fused import plain_ops
from peft_motion.precision import autocast, native_bf16


# "bf16 plain": bf16 inside plain_ops(); "bf16 glibc": bf16 outside keep_freed_memory(). The glibc one comes first.
VARIANTS = ("bf16 glibc", "fp32", "bf16", "bf16 plain")
MODELS = {"ynet": (YNet, YNetConfig, ["encoder"]), "ynet_mod": (YNetMod, YNetModConfig, ["agent"])}


CONVOLUTIONS = {"convolution", "convolution_backward", "_convolution_pointwise"}  # aten's and oneDNN's fused one


def _named_bytes(values) -> int:
    """Bytes of the tensors among ``values`` (an op's arguments or outputs), each counted at most at its storage's."""
    tensors = [v for v in values if isinstance(v, torch.Tensor)]
    tensors += [t for v in values if isinstance(v, (list, tuple)) for t in v if isinstance(t, torch.Tensor)]
    return sum(min(t.numel() * t.element_size(), t.untyped_storage().nbytes()) for t in tensors)


class StepClock(TorchDispatchMode):
    """Wall seconds of the ops run under it, split into convolutions (forward, backward, oneDNN's fused forward) and
    the rest, with the bytes the rest name (arguments and outputs; views skipped)."""

    def __init__(self):
        super().__init__()
        self.conv_seconds = self.rest_seconds = 0.0
        self.rest_bytes = 0

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        start = time.perf_counter()
        out = func(*args, **kwargs)
        seconds = time.perf_counter() - start
        if func.overloadpacket.__name__ in CONVOLUTIONS:
            self.conv_seconds += seconds
        elif not func.is_view:
            self.rest_seconds += seconds
            outputs = out if isinstance(out, (list, tuple)) else (out,)
            self.rest_bytes += _named_bytes([*args, *kwargs.values()]) + _named_bytes(outputs)
        return out


def copy_bandwidth(nbytes: int = 256 * 2**20, repeats: int = 5) -> float:
    """Best GB/s (bytes read + written) of copying an ``nbytes`` tensor into another, over ``repeats`` copies."""
    src = torch.rand(nbytes // 4)
    dst = torch.empty_like(src)
    dst.copy_(src)
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        dst.copy_(src)
        best = min(best, time.perf_counter() - start)
    return 2 * src.numel() * src.element_size() / best / 1e9


def matmul_peak(size: int, dtype: torch.dtype, repeats: int = 20, warmup: int = 3) -> float:
    """Best GFLOP/s of a ``size x size`` matmul in ``dtype``, over ``repeats`` calls after ``warmup`` ones."""
    a, b = torch.randn(size, size, dtype=dtype), torch.randn(size, size, dtype=dtype)
    for _ in range(warmup):
        a @ b
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        a @ b
        best = min(best, time.perf_counter() - start)
    return 2 * size**3 / best / 1e9


def build(model_name: str, method: str, layout: str):
    model_cls, config_cls, groups = MODELS[model_name]
    torch.manual_seed(0)
    model = model_cls(config_cls.from_preset("sdd_shortterm"))
    if layout == "channels_last":
        model.to(memory_format=torch.channels_last)
    if method == "mosa":
        model = get_peft_model(model, MoSAConfig(r=1, groups=groups))
    model.train()
    optimizer = torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=1e-5)
    return model, optimizer


def make_batch(config, batch: int, height: int, width: int) -> dict[str, torch.Tensor]:
    generator = torch.Generator().manual_seed(0)
    scene = torch.rand(1, config.semantic_classes, height, width, generator=generator)
    observed_maps = torch.rand(batch, config.obs_len, height, width, generator=generator) * 2
    future = torch.rand(batch, config.pred_len, 2, generator=generator) * torch.tensor([width - 1.0, height - 1.0])
    return {"scene": scene, "observed_maps": observed_maps, "future": future}


def step(model, optimizer, batch, variant: str) -> None:
    precision, plain = variant.split()[0], variant.endswith("plain")
    optimizer.zero_grad(set_to_none=True)
    with autocast(precision), plain_ops() if plain else contextlib.nullcontext():
        loss = model(**batch).loss
    loss.backward()
    optimizer.step()


def time_case(model_name, method, height, width, layout, batch_size, repeats, peak: dict, gemm: int) -> dict:
    """Median seconds per step of each variant, the step's FLOPs and the clocked bf16 step's split; raises ``peak``
    (GFLOP/s per precision, GB/s for ``copy``) to the best rates seen in the rounds."""
    model, optimizer = build(model_name, method, layout)
    batch = make_batch(model.config, batch_size, height, width)
    with FlopCounterMode(display=False) as counter:
        step(model, optimizer, batch, "fp32")
    flops = counter.get_total_flops()
    times = {variant: [] for variant in VARIANTS}

    def timed(variant: str) -> None:
        start = time.perf_counter()
        step(model, optimizer, batch, variant)
        times[variant].append(time.perf_counter() - start)

    for round_index in range(repeats + 1):  # the first round warms up
        timed("bf16 glibc")
        with keep_freed_memory():  # leaving it trims the heap: the next round's glibc step starts from the defaults
            step(model, optimizer, batch, "fp32")  # untimed: the heap grows back to the largest step's
            for variant in VARIANTS[1:]:
                timed(variant)
        if round_index == 0:
            for seconds in times.values():
                seconds.clear()
        for precision, dtype in (("fp32", torch.float32), ("bf16", torch.bfloat16)):
            peak[precision] = max(peak[precision], matmul_peak(gemm, dtype, repeats=3, warmup=1))
        peak["copy"] = max(peak["copy"], copy_bandwidth(repeats=2))
    with keep_freed_memory():
        step(model, optimizer, batch, "bf16")  # the heap grows back after the round's trim
        with StepClock() as clock:
            step(model, optimizer, batch, "bf16")
    split = {"conv s": clock.conv_seconds, "rest s": clock.rest_seconds, "rest bytes": clock.rest_bytes}
    return {"flops": flops, **split, **{v: statistics.median(t) for v, t in times.items()}}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--models", nargs="+", default=list(MODELS), choices=list(MODELS))
    parser.add_argument("--methods", nargs="+", default=["full", "mosa"], choices=["full", "mosa"])
    parser.add_argument("--sizes", nargs="+", default=["128x128", "256x256", "416x512"])
    parser.add_argument("--layouts", nargs="+", default=["channels_last"], choices=["contiguous", "channels_last"])
    parser.add_argument("--batch", type=int, default=10)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--gemm", type=int, default=2048, help="side of the square matmuls that measure the peak")
    args = parser.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    print(f"threads {torch.get_num_threads()}, native bf16: {native_bf16('cpu')}")
    peak = {
        "fp32": matmul_peak(args.gemm, torch.float32),
        "bf16": matmul_peak(args.gemm, torch.bfloat16),
        "copy": copy_bandwidth(),
    }
    print(
        f"matmul peak at the start ({args.gemm}^2): fp32 {peak['fp32']:.0f} GFLOP/s, bf16 {peak['bf16']:.0f} GFLOP/s;"
        f" copy {peak['copy']:.1f} GB/s"
    )
    rows = []
    for model_name in args.models:
        for method in args.methods:
            for size in args.sizes:
                height, width = (int(v) for v in size.split("x"))
                for layout in args.layouts:
                    r = time_case(model_name, method, height, width, layout, args.batch, args.repeats, peak, args.gemm)
                    rows.append((f"{model_name:<9}{method:<7}{size:<9}{layout:<15}", r))
                    print(f"measured {model_name} {method} {size} {layout}", file=sys.stderr, flush=True)
    print(
        f"matmul peak, best over the run: fp32 {peak['fp32']:.0f} GFLOP/s, bf16 {peak['bf16']:.0f} GFLOP/s;"
        f" copy {peak['copy']:.1f} GB/s"
    )
    case = f"{'model':<9}{'method':<7}{'canvas':<9}{'layout':<15}"
    print(
        f"{case}{'GFLOP':>7}{'fp32 s':>9}{'bf16 s':>9}{'fp32 /s':>9}{'bf16 /s':>9}{'bf16 x':>8}{'fp32 %pk':>10}"
        f"{'bf16 %pk':>10}{'plain s':>9}{'fused x':>9}{'glibc s':>9}{'heap x':>8}"
    )
    for label, r in rows:
        gflop = r["flops"] / 1e9
        print(
            f"{label}{gflop:>7.0f}{r['fp32']:>9.3f}{r['bf16']:>9.3f}{args.batch / r['fp32']:>9.2f}"
            f"{args.batch / r['bf16']:>9.2f}{r['fp32'] / r['bf16']:>8.2f}{100 * gflop / r['fp32'] / peak['fp32']:>9.1f}%"
            f"{100 * gflop / r['bf16'] / peak['bf16']:>9.1f}%{r['bf16 plain']:>9.3f}{r['bf16 plain'] / r['bf16']:>9.2f}"
            f"{r['bf16 glibc']:>9.3f}{r['bf16 glibc'] / r['bf16']:>8.2f}"
        )
    print("where the bf16 step's time goes (one clocked step):")
    print(
        f"{case}{'bf16 s':>9}{'conv s':>8}{'ceil %pk':>10}{'rest s':>8}{'rest GB':>9}{'rest GB/s':>11}{'copy GB/s':>11}"
        f"{'35% rest s':>12}"
    )
    for label, r in rows:
        gflop = r["flops"] / 1e9
        budget = r["rest s"] - (r["bf16"] - gflop / (0.35 * peak["bf16"]))
        print(
            f"{label}{r['bf16']:>9.3f}{r['conv s']:>8.3f}{100 * gflop / r['conv s'] / peak['bf16']:>9.1f}%"
            f"{r['rest s']:>8.3f}{r['rest bytes'] / 1e9:>9.2f}{r['rest bytes'] / 1e9 / r['rest s']:>11.1f}"
            f"{peak['copy']:>11.1f}{budget:>12.3f}"
        )


if __name__ == "__main__":
    main()
