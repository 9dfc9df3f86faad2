"""`python -m smplx_jax.cli`: the same as the `smplx-jax` console script."""

import sys

from smplx_jax.cli._main import main

sys.exit(main())
