"""JAX's persistent compilation cache for the fitter: on by default, for library users as for the command line.

A fit compiles a few large programs (one per stage and shape); with the cache a new process that fits the same
shapes loads them from disk instead of compiling again.
"""

from __future__ import annotations

import os
from pathlib import Path

CACHE_ENV = "SMPLX_JAX_CACHE"
"""Environment variable: folder of the cache, or 'off' (also 0, none, false). Default ~/.cache/smplx-jax/jax."""
MIN_COMPILE_SECONDS = 0.5
"""Programs that compile faster than this are not cached."""


def enable_compilation_cache() -> str | None:
    """Turn on JAX's persistent compilation cache (a second run skips most compilation); returns its folder.

    Called by :func:`smplx_jax.fit`; idempotent.

    Folder: ``$SMPLX_JAX_CACHE``, or ``$XDG_CACHE_HOME/smplx-jax/jax`` (default ``~/.cache/smplx-jax/jax``);
    ``SMPLX_JAX_CACHE=off`` disables it. Leaves a cache that the caller configured alone.
    """
    import jax

    setting = os.environ.get(CACHE_ENV, "")
    if setting.lower() in ("off", "0", "none", "false"):
        return None
    configured = getattr(jax.config, "jax_compilation_cache_dir")
    if configured:
        return configured
    folder = Path(setting) if setting else Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / \
        "smplx-jax" / "jax"
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    jax.config.update("jax_compilation_cache_dir", str(folder))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_SECONDS)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return str(folder)
