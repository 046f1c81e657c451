"""The ``peft-motion`` command: thin argparse front end over the library.

Each command group lives in the module that owns its work and adds its sub-commands here through an
``add_*_commands(subparsers)`` function; this file only assembles them.
"""

import argparse
import sys


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="peft-motion", description=__doc__.splitlines()[0])
    subparsers = parser.add_subparsers(dest="command", required=True)
    # Data commands (prepare, synth) — owned by peft_motion/data/commands.py.
    from peft_motion.data.commands import add_data_commands

    add_data_commands(subparsers)
    # Training commands (pretrain, adapt, evaluate, visualize, benchmark, demo) — owned by peft_motion/training/commands.py.
    from peft_motion.training.commands import add_training_commands

    add_training_commands(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return int(args.handler(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
