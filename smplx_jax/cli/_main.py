"""The `smplx-jax` command line: a thin layer over the library; subcommand NAME lives in `smplx_jax.cli._NAME`."""

from __future__ import annotations

import argparse
import importlib
import sys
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


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; returns the exit code (0 success, 2 bad input, 130 interrupted, 143 stopped by SIGTERM)."""
    available = _available_commands()
    parser = _build_parser(available)
    args = parser.parse_args(argv)
    try:
        return int(available[args.command].run(args) or 0)
    except (ValueError, FileNotFoundError, IsADirectoryError, PermissionError) as error:
        print(f"smplx-jax {args.command}: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as error:  # Ctrl-C, or SIGTERM where a command turns it into a KeyboardInterrupt
        detail = f" ({error})" if str(error) else ""
        print(f"smplx-jax {args.command}: interrupted{detail}", file=sys.stderr)
        return int(getattr(error, "exit_code", 130))
