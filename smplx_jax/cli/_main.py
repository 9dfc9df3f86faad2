"""The `smplx-jax` command line: a thin layer over the library; subcommand NAME lives in `smplx_jax.cli._NAME`."""

from __future__ import annotations

import argparse
import contextlib
import importlib
import signal
import sys
import threading
from types import ModuleType

COMMANDS = ("demo", "detect", "fit", "run", "batch", "eval", "render", "view", "forward", "export", "convert")


def _build_parser(available: dict[str, ModuleType]) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="smplx-jax", description="Multi-view video to SMPL-X bodies.")
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, module in available.items():
        sub = subparsers.add_parser(name, help=module.HELP, description=module.HELP)
        module.add_arguments(sub)
    return parser


def _available_commands() -> dict[str, ModuleType]:
    available: dict[str, ModuleType] = {}
    for name in COMMANDS:
        try:
            available[name] = importlib.import_module(f"smplx_jax.cli._{name}")
        except ModuleNotFoundError as error:
            if error.name != f"smplx_jax.cli._{name}":
                raise
    return available


class Stopped(KeyboardInterrupt):
    """The command was stopped by SIGTERM (raised in the main thread, so that every ``finally`` runs: temporary files
    are removed, workers stopped)."""

    exit_code = 128 + signal.SIGTERM
    """The shell's code for a process ended by SIGTERM (143)."""


@contextlib.contextmanager
def _signals_end_cleanly():
    """While inside: SIGTERM raises `Stopped` (instead of ending the process where it stands); on the way out, by
    any exception, the temporary files of this process's atomic writes are removed."""
    previous = None
    if threading.current_thread() is threading.main_thread():
        def stop(signum, frame):
            raise Stopped("stopped by SIGTERM")

        previous = signal.signal(signal.SIGTERM, stop)
    try:
        yield
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
        atomic = sys.modules.get("smplx_jax.io._atomic")  # not imported: no temporary file was made
        if atomic is not None:
            atomic.remove_own_temporaries()


def os_error_line(error: OSError) -> str:
    """One line for an OSError: our own message, or the file system's reason with the path(s) it names."""
    if error.errno is None or not error.strerror:
        return str(error)
    if error.filename is None:
        return error.strerror
    paths = f"{error.filename} -> {error.filename2}" if error.filename2 is not None else f"{error.filename}"
    return f"{paths}: {error.strerror}"


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; returns the exit code (0 success, 2 bad input or a refusal of the file system, 130 interrupted,
    143 stopped by SIGTERM)."""
    available = _available_commands()
    parser = _build_parser(available)
    args = parser.parse_args(argv)
    try:
        with _signals_end_cleanly():
            return int(available[args.command].run(args) or 0)
    except ValueError as error:
        print(f"smplx-jax {args.command}: error: {error}", file=sys.stderr)
        return 2
    except OSError as error:  # a missing file, a name too long, no space left, permission refused
        print(f"smplx-jax {args.command}: error: {os_error_line(error)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as error:  # Ctrl-C, or SIGTERM (`Stopped`, detection's own `Terminated`)
        detail = f" ({error})" if str(error) else ""
        print(f"smplx-jax {args.command}: interrupted{detail}", file=sys.stderr)
        return int(getattr(error, "exit_code", 130))
