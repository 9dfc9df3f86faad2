"""The `smplx-jax` command line (`smplx-jax COMMAND ...` or `python -m smplx_jax.cli COMMAND ...`).

The top floor: a thin layer over the library that may import every other floor. Subcommand NAME is the module
`_NAME` (`HELP`, `add_arguments(parser)`, `run(args)`); each imports the heavy modules it needs inside `run`.
"""

from smplx_jax.cli._main import COMMANDS, main

__all__ = ["COMMANDS", "main"]
