"""Cost of MoSA against the same base Y-Net in one run: training step vs full fine-tuning, inference vs base.

Measures, on the authors' short-term Y-Net (batch 10 agents of one 256x256 scene by default; ``--size 416x512`` is a
whole SDD scene at resize 0.25), in each memory layout (NCHW, and channels_last, which ``MotionTrainer`` uses on
CPU) and each precision (``fp32``, and ``bf16``: the package's autocast around the forward):

- a MoSA adaptation step (forward + backward + Adam over the adapter parameters, r=1 on all 9 encoder convs)
  against a full fine-tuning step (the same over all parameters);
- the floor of any encoder adapter: a step that trains only the first conv's bias, so it computes every input
  gradient MoSA needs (through both frozen decoders and encoder stages 1-4) and no weight gradient at all;
- MoSA inference merged (``merge_adapter``) and unmerged against the base model's forward.

The MoSA step's targets: at most 0.80x the full fine-tuning step, and at most 0.03 above the floor's ratio.

Each round times every variant once, in a shuffled order, so that load drift hits all of them alike; the report
gives best-of and median ratios. On CPU the clock is the process's CPU time (with ``--threads 1`` that is the work
done, nearly independent of other load on a shared machine); on CUDA it is wall time after synchronising. Everything
runs inside ``peft_motion.memory.keep_freed_memory``, as ``MotionTrainer`` trains; ``--malloc glibc`` keeps glibc's
defaults instead.

    python bench/bench_adapters.py [--batch 10] [--size 256 | HxW] [--repeats 5] [--infer-repeats 15] [--device cpu]
        [--threads N] [--layouts contiguous channels_last] [--precisions fp32 bf16] [--malloc kept|glibc]
"""

from __future__ import annotations

import argparse
import copy
import random
import statistics
import time

import torch
from peft import get_peft_model

from peft_motion import MoSAConfig, YNet, YNetConfig
from peft_motion.memory import keep_freed_memory
from peft_motion.precision import autocast


MOSA_VS_FULL_TARGET = 0.80  # the MoSA step at most this fraction of the full fine-tuning step
MOSA_ABOVE_FLOOR_TARGET = 0.03  # and at most this much above the floor's ratio


def parse_size(text: str) -> tuple[int, int]:
    """``"256"`` (square) or ``"416x512"`` (H x W)."""
    height, _, width = text.partition("x")
    return int(height), int(width or height)


def make_batch(config: YNetConfig, batch: int, size: tuple[int, int], device: torch.device) -> dict[str, torch.Tensor]:
    generator = torch.Generator().manual_seed(0)
    scene = torch.rand(1, config.semantic_classes, *size, generator=generator)
    observed_maps = torch.rand(batch, config.obs_len, *size, generator=generator) * 2
    future = torch.rand(batch, config.pred_len, 2, generator=generator) * (min(size) - 1)
    return {"scene": scene.to(device), "observed_maps": observed_maps.to(device), "future": future.to(device)}


def training_step(model, optimizer, batch, precision: str) -> None:
    optimizer.zero_grad(set_to_none=True)
    with autocast(precision, batch["scene"].device.type):
        loss = model(**batch).loss
    loss.backward()
    optimizer.step()


def synchronize(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize()


def interleaved_timings(fns: dict[str, callable], repeats: int, device: torch.device) -> dict[str, list[float]]:
    """Run each fn once to warm up, then ``repeats`` rounds of all of them in a shuffled order; seconds per run."""
    for fn in fns.values():
        fn()
    # On CPU, the process's CPU time: other load on a shared machine then hardly changes the numbers.
    clock = time.process_time if device.type == "cpu" else time.perf_counter
    order = random.Random(0)
    times = {name: [] for name in fns}
    for _ in range(repeats):
        names = list(fns)
        order.shuffle(names)
        for name in names:
            synchronize(device)
            start = clock()
            fns[name]()
            synchronize(device)
            times[name].append(clock() - start)
    return times


def report(label: str, ours: str, reference: str, times: dict[str, list[float]], target: float) -> None:
    """One line: best and median times of ``ours`` and ``reference`` and their ratios (best-of is the robust one
    on a shared machine, where other load only ever adds time)."""
    best = {name: min(times[name]) for name in (ours, reference)}
    median = {name: statistics.median(times[name]) for name in (ours, reference)}
    print(
        f"{label:<26} {reference} {best[reference] * 1e3:8.1f} ms  {ours} {best[ours] * 1e3:8.1f} ms  "
        f"ratio best {best[ours] / best[reference]:.3f}  median {median[ours] / median[reference]:.3f}  "
        f"(target <= {target:.2f})"
    )


def conv_forms(
    config: YNetConfig, batch: int, size: tuple[int, int], rank: int, repeats: int, device: torch.device
) -> dict:
    """Forward + backward of the first encoder conv adapted two ways: one conv with ``W + delta`` (what MoSA's kernel
    layout does) against the base conv plus a second conv with ``delta``; the frozen ``W`` needs no gradient."""
    torch.manual_seed(0)
    c_in, c_out, k = config.semantic_classes + config.obs_len, config.encoder_channels[0], 3
    x = torch.randn(batch, c_in, *size, device=device)
    weight = torch.randn(c_out, c_in, k, k, device=device)
    lora_a = torch.randn(rank * k, c_in * k, device=device, requires_grad=True)
    lora_b = torch.randn(c_out * k, rank * k, device=device, requires_grad=True)

    def folded():
        delta = (lora_b @ lora_a).view(weight.shape) / rank
        torch.nn.functional.conv2d(x, weight + delta, padding=1).sum().backward()

    def two_convs():
        delta = (lora_b @ lora_a).view(weight.shape) / rank
        (
            torch.nn.functional.conv2d(x, weight, padding=1) + torch.nn.functional.conv2d(x, delta, padding=1)
        ).sum().backward()

    return interleaved_timings({"folded": folded, "two_convs": two_convs}, repeats, device)


LAYOUTS = {"contiguous": torch.contiguous_format, "channels_last": torch.channels_last}


def first_conv_bias_only(base: YNet) -> tuple[YNet, list[torch.nn.Parameter]]:
    """The base with only the first encoder conv's bias trainable: the no-weight-gradient floor of a step."""
    model = copy.deepcopy(base).requires_grad_(False).train()
    bias = model.encoder.stages[0][0].bias
    bias.requires_grad_(True)
    return model, [bias]


def compare(base: YNet, layout: str, precision: str, batch: dict, args, device: torch.device) -> None:
    """Print the step and inference ratios of one memory layout and precision."""
    base = copy.deepcopy(base).to(memory_format=LAYOUTS[layout])
    inputs = {"scene": batch["scene"], "observed_maps": batch["observed_maps"]}
    full = copy.deepcopy(base).train()
    full_optimizer = torch.optim.Adam(full.parameters(), lr=5e-5)
    mosa = get_peft_model(copy.deepcopy(base), MoSAConfig(r=args.rank, groups=["encoder"])).train()
    mosa_optimizer = torch.optim.Adam([p for p in mosa.parameters() if p.requires_grad], lr=5e-3)
    floor, floor_parameters = first_conv_bias_only(base)
    floor_optimizer = torch.optim.Adam(floor_parameters, lr=5e-3)
    step = interleaved_timings(
        {
            "full": lambda: training_step(full, full_optimizer, batch, precision),
            "mosa": lambda: training_step(mosa, mosa_optimizer, batch, precision),
            "floor": lambda: training_step(floor, floor_optimizer, batch, precision),
        },
        args.repeats,
        device,
    )

    base.eval()
    served = get_peft_model(copy.deepcopy(base), MoSAConfig(r=args.rank, groups=["encoder"], init_weights=False))
    served.eval()
    merged = copy.deepcopy(served)
    merged.merge_adapter()
    with torch.inference_mode(), autocast(precision, device.type):
        infer = interleaved_timings(
            {
                "base": lambda: base(**inputs),
                "unmerged": lambda: served(**inputs),
                "merged": lambda: merged(**inputs),
            },
            args.infer_repeats,
            device,
        )
    trainable = sum(p.numel() for p in mosa.parameters() if p.requires_grad)
    print(f"-- layout {layout}, {precision}: MoSA r={args.rank} on 9 encoder convs ({trainable:,} trainable)")
    report("MoSA step vs full FT", "mosa", "full", step, MOSA_VS_FULL_TARGET)
    report("floor step vs full FT", "floor", "full", step, MOSA_VS_FULL_TARGET)
    above = {
        kind: pick(step["mosa"]) / pick(step["full"]) - pick(step["floor"]) / pick(step["full"])
        for kind, pick in (("best", min), ("median", statistics.median))
    }
    print(
        f"{'MoSA above floor':<26} best {above['best']:+.3f}  median {above['median']:+.3f}  "
        f"(target <= {MOSA_ABOVE_FLOOR_TARGET:+.2f})"
    )
    report("merged MoSA vs base", "merged", "base", infer, 1.02)
    report("unmerged MoSA vs base", "unmerged", "base", infer, 1.05)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=10)
    parser.add_argument("--size", type=parse_size, default=(256, 256), help="side, or HxW (e.g. 416x512)")
    parser.add_argument("--repeats", type=int, default=5, help="rounds of the training-step comparison")
    parser.add_argument("--infer-repeats", type=int, default=15, help="rounds of the (cheaper) inference comparisons")
    parser.add_argument("--rank", type=int, default=1)
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    parser.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's choice)")
    parser.add_argument("--layouts", nargs="+", choices=sorted(LAYOUTS), default=list(LAYOUTS))
    parser.add_argument("--precisions", nargs="+", choices=("fp32", "bf16"), default=["fp32", "bf16"])
    parser.add_argument("--malloc", choices=("kept", "glibc"), default="kept", help="keep_freed_memory, or not")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    torch.manual_seed(0)
    config = YNetConfig.from_preset("sdd_shortterm")
    base = YNet(config).to(device)
    batch = make_batch(config, args.batch, args.size, device)
    print(
        f"device={device} clock={'process CPU time' if device.type == 'cpu' else 'wall'} "
        f"threads={torch.get_num_threads()} batch={args.batch} size={args.size[0]}x{args.size[1]} "
        f"repeats={args.repeats}/{args.infer_repeats} malloc={args.malloc}"
    )
    with keep_freed_memory(args.malloc == "kept"):
        for layout in args.layouts:
            for precision in args.precisions:
                compare(base, layout, precision, batch, args, device)
        forms = conv_forms(config, args.batch, args.size, args.rank, args.infer_repeats, device)
    print("-- one adapted conv")
    report("conv(W+dW) vs two convs", "folded", "two_convs", forms, 1.0)


if __name__ == "__main__":
    main()
