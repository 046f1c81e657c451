"""The ``peft-motion`` command: thin argparse front end over the library.

Each command group lives in the module that owns its work and adds its sub-commands here through an
``add_*_commands(subparsers)`` function; this file only assembles them. Errors from what the user gave (the
package's ``PeftMotionError`` types) and a SIGTERM print one line,
``peft-motion <command>: error: …``; ``--debug`` (anywhere on the line) or ``PEFT_MOTION_DEBUG=1`` shows the
traceback instead. Under ``torchrun`` the command destroys the process group before it returns.
"""

import argparse
import os
import sys


DEBUG_ENV = "PEFT_MOTION_DEBUG"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="peft-motion", description=__doc__.splitlines()[0])
    parser.add_argument(
        "--debug", action="store_true", help=f"show tracebacks instead of one-line errors (or set {DEBUG_ENV}=1)"
    )
    subparsers = parser.add_subparsers(dest="command", required=True)
    # Data commands (prepare, synth) — owned by peft_motion/data/commands.py.
    from peft_motion.data.commands import add_data_commands

    add_data_commands(subparsers)
    # Training commands (pretrain, adapt, evaluate, visualize, benchmark, demo) — owned by peft_motion/training/commands.py.
    from peft_motion.training.commands import add_training_commands

    add_training_commands(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv or os.environ.get(DEBUG_ENV, "") not in ("", "0")
    args = build_parser().parse_args([a for a in argv if a != "--debug"])
    command = " ".join(filter(None, (args.command, getattr(args, "dataset", None))))
    from peft_motion.errors import PeftMotionError

    finished = False
    try:
        code = int(args.handler(args) or 0)
        finished = True
        return code
    except PeftMotionError as error:
        if debug:
            raise
        _error_line(command, str(error))
        return 2
    except KeyboardInterrupt as error:
        # A signal turned into an interrupt (the benchmark's SIGTERM handler raises "signal N"); Ctrl-C goes on.
        if debug or not str(error).startswith("signal "):
            raise
        import signal

        number = int(str(error).rsplit(" ", 1)[-1])
        _error_line(command, f"interrupted by signal {number} ({signal.Signals(number).name}); finished work is kept")
        return 128 + number
    finally:
        _leave_process_group(finished)


def _leave_process_group(finished: bool) -> None:
    """Destroy the ``torch.distributed`` group a ``torchrun`` launch created, after a barrier when the command finished.

    Left alive, its gloo threads are torn down at interpreter exit, which once aborted a process after its work was
    done ("terminate called without an active exception"). No barrier after an error: the other processes may never
    reach it (torchrun stops them).
    """
    distributed = sys.modules.get("torch.distributed")
    if distributed is None or not distributed.is_available() or not distributed.is_initialized():
        return
    if finished:
        distributed.barrier()
    distributed.destroy_process_group()


def _error_line(command: str, message: str) -> None:
    """``peft-motion <command>: error: <message>``, the message folded into one line."""
    print(f"peft-motion {command}: error: {' '.join(message.split())}", file=sys.stderr)


if __name__ == "__main__":
    sys.exit(main())
