"""Run by ``torchrun`` in test_distributed.py: MotionTrainer over the tiny experiment in every process."""

import json
import sys

import torch
from transformers import set_seed

from peft_motion.training.benchmark.experiment import model_config, new_model
from peft_motion.training.datasets.windows import build_experiment_data
from peft_motion.training.schema.config import load_experiment_config
from peft_motion.training.trainer import MotionTrainer, motion_training_arguments


def main(config_path: str, out_path: str) -> None:
    torch.set_num_threads(1)
    config = load_experiment_config(config_path)
    data = build_experiment_data(config, model_config(config))
    set_seed(0)
    args = motion_training_arguments(
        str(config.output_dir),
        learning_rate=1e-3,
        num_train_epochs=2,
        batch_size=2,
        num_samples=5,
        show_progress=False,
        ddp_backend="gloo",
    )
    trainer = MotionTrainer(
        model=new_model(config),
        args=args,
        train_dataset=data.target_subset(8, 1),
        eval_dataset=data.target_val,
        data_collator=data.collator,
        num_samples=5,
    )
    trainer.train()
    prediction = trainer.predict(data.target_test)
    weights = torch.cat([p.detach().flatten() for p in trainer.model.parameters()])
    gathered = [torch.zeros_like(weights) for _ in range(args.world_size)]
    torch.distributed.all_gather(gathered, weights)
    if trainer.is_world_process_zero():
        report = {
            "world_size": args.world_size,
            "global_step": trainer.state.global_step,
            "num_predictions": int(prediction.predictions[0].shape[0]),
            "num_test": len(data.target_test),
            "test_ids": sorted(prediction.label_ids[3].tolist()),
            "weights_in_sync": all(torch.equal(gathered[0], g) for g in gathered),
            "metrics": prediction.metrics,
        }
        with open(out_path, "w") as handle:
            json.dump(report, handle)
    # Leaving with the gloo group alive let its threads be torn down at exit: once, in CI, rank 0 aborted there
    # ("terminate called without an active exception") after the work was done.
    torch.distributed.barrier()
    torch.distributed.destroy_process_group()


if __name__ == "__main__":
    main(*sys.argv[1:])
