"""Cost of MoSA against the same base Y-Net in one run: training step vs full fine-tuning, inference vs base.

Measures, on the authors' short-term Y-Net (batch 10 agents of one 256x256 scene by default):

- a MoSA adaptation step (forward + backward + Adam over the adapter parameters, r=1 on all 9 encoder convs)
  against a full fine-tuning step (the same over all parameters);
- MoSA inference merged (``merge_adapter``) and unmerged against the base model's forward.

Timings are medians over interleaved repeats (A, B, A, B, ...) so that load drift hits both sides alike.

    python bench/bench_adapters.py [--batch 10] [--size 256] [--repeats 5] [--device cpu] [--threads N]
"""

from __future__ import annotations

import argparse
import copy
import statistics
import time

import torch
from peft import get_peft_model

from peft_motion import MoSAConfig, YNet, YNetConfig


def make_batch(config: YNetConfig, batch: int, size: int, device: torch.device) -> dict[str, torch.Tensor]:
    generator = torch.Generator().manual_seed(0)
    scene = torch.rand(1, config.semantic_classes, size, size, generator=generator)
    observed_maps = torch.rand(batch, config.obs_len, size, size, generator=generator) * 2
    future = torch.rand(batch, config.pred_len, 2, generator=generator) * (size - 1)
    return {"scene": scene.to(device), "observed_maps": observed_maps.to(device), "future": future.to(device)}


def training_step(model, optimizer, batch) -> None:
    optimizer.zero_grad(set_to_none=True)
    model(**batch).loss.backward()
    optimizer.step()


def synchronize(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize()


def interleaved_medians(fns: dict[str, callable], repeats: int, device: torch.device) -> dict[str, float]:
    """Run each fn once to warm up, then ``repeats`` rounds of all of them; median seconds per fn."""
    for fn in fns.values():
        fn()
    times = {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            synchronize(device)
            start = time.perf_counter()
            fn()
            synchronize(device)
            times[name].append(time.perf_counter() - start)
    return {name: statistics.median(values) for name, values in times.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=10)
    parser.add_argument("--size", type=int, default=256)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--rank", type=int, default=1)
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    parser.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's choice)")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    torch.manual_seed(0)
    config = YNetConfig.from_preset("sdd_shortterm")
    base = YNet(config).to(device)
    batch = make_batch(config, args.batch, args.size, device)
    inputs = {"scene": batch["scene"], "observed_maps": batch["observed_maps"]}

    full = copy.deepcopy(base).train()
    full_optimizer = torch.optim.Adam(full.parameters(), lr=5e-5)
    mosa = get_peft_model(copy.deepcopy(base), MoSAConfig(r=args.rank, groups=["encoder"])).train()
    mosa_optimizer = torch.optim.Adam([p for p in mosa.parameters() if p.requires_grad], lr=5e-3)
    step = interleaved_medians(
        {
            "full": lambda: training_step(full, full_optimizer, batch),
            "mosa": lambda: training_step(mosa, mosa_optimizer, batch),
        },
        args.repeats,
        device,
    )

    base.eval()
    served = get_peft_model(copy.deepcopy(base), MoSAConfig(r=args.rank, groups=["encoder"], init_weights=False))
    served.eval()
    merged = copy.deepcopy(served)
    merged.merge_adapter()
    with torch.inference_mode():
        infer = interleaved_medians(
            {
                "base": lambda: base(**inputs),
                "unmerged": lambda: served(**inputs),
                "merged": lambda: merged(**inputs),
            },
            args.repeats,
            device,
        )

    trainable = sum(p.numel() for p in mosa.parameters() if p.requires_grad)
    print(
        f"device={device} threads={torch.get_num_threads()} batch={args.batch} size={args.size} "
        f"repeats={args.repeats} MoSA r={args.rank} on 9 encoder convs ({trainable:,} trainable)"
    )
    print(f"train step  full FT {step['full'] * 1e3:9.1f} ms   MoSA {step['mosa'] * 1e3:9.1f} ms   "
          f"ratio {step['mosa'] / step['full']:.3f} (target <= 0.70)")  # fmt: skip
    print(f"inference   base    {infer['base'] * 1e3:9.1f} ms   merged {infer['merged'] * 1e3:7.1f} ms   "
          f"ratio {infer['merged'] / infer['base']:.3f} (target <= 1.02)")  # fmt: skip
    print(f"inference   base    {infer['base'] * 1e3:9.1f} ms   unmerged {infer['unmerged'] * 1e3:5.1f} ms   "
          f"ratio {infer['unmerged'] / infer['base']:.3f} (target <= 1.05)")  # fmt: skip


if __name__ == "__main__":
    main()
