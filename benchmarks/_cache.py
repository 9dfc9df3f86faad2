"""JAX's persistent compilation cache in the benchmarks: off unless ``--cache`` is given, so "first call" is cold.

A first call that finds its programs in the persistent cache (``jax_compilation_cache_dir``) skips most of the
compile and reads as if compilation were cheap. The library turns the cache on (``enable_compilation_cache``: in
``smplx_jax.fitting``, called by ``fit``; in ``smplx_jax.cli._fit`` before, called by the commands) unless
``SMPLX_JAX_CACHE=off``, so :func:`configure` must run before ``jax`` and ``smplx_jax`` are imported: it sets
``SMPLX_JAX_CACHE=off`` and ``JAX_ENABLE_COMPILATION_CACHE=false`` (which also overrides a
``JAX_COMPILATION_CACHE_DIR`` of the caller's). With ``--cache`` it leaves the environment alone, and the script
turns the cache on the way the library does (:func:`enable`): first calls then show what a second run sees.
Subprocesses (``fit_speed.py --compare``) inherit the environment.

This module imports nothing but the standard library.
"""

from __future__ import annotations

import os
import sys
from typing import Any

FLAG = "--cache"
"""Command-line flag that keeps the persistent compilation cache on."""
HELP = ("keep JAX's persistent compilation cache on, as the smplx-jax commands do (default: off, so that the first "
        "call is a cold compile)")
SETTINGS_OFF = {"SMPLX_JAX_CACHE": "off", "JAX_ENABLE_COMPILATION_CACHE": "false"}
"""Environment of a cold run: the library's cache switch and JAX's own."""
_wanted: bool | None = None
"""The answer of the first :func:`configure` of this process (a script that imports another configures twice)."""


def configure(argv: list[str] | None = None) -> bool:
    """Before jax is imported: turn the persistent cache off unless ``--cache`` is in ``argv`` (default
    ``sys.argv[1:]``). Returns whether the cache is wanted."""
    global _wanted
    if _wanted is not None:
        return _wanted
    argv = sys.argv[1:] if argv is None else argv
    if FLAG not in argv:
        if "jax" in sys.modules:
            raise RuntimeError("benchmarks/_cache.configure must run before jax is imported (it sets JAX's "
                               "environment); call it at the top of the script")
        os.environ.update(SETTINGS_OFF)
    _wanted = FLAG in argv
    return _wanted


def enable() -> str | None:
    """Turn the persistent cache on the way the library does; returns its folder (None if it stays off)."""
    try:
        from smplx_jax.fitting import enable_compilation_cache
    except ImportError:  # before the cache moved into the library (the commands turned it on)
        from smplx_jax.cli._fit import enable_compilation_cache
    return enable_compilation_cache()


def describe() -> dict[str, Any]:
    """The persistent cache as this process has it: on or off, its folder, and the settings that decided it."""
    import jax

    folder = jax.config.jax_compilation_cache_dir
    enabled = bool(jax.config.jax_enable_compilation_cache) and bool(folder)
    return {"persistent_cache": enabled, "cache_dir": folder if enabled else None,
            "jax_enable_compilation_cache": bool(jax.config.jax_enable_compilation_cache),
            "jax_compilation_cache_dir": folder, "SMPLX_JAX_CACHE": os.environ.get("SMPLX_JAX_CACHE")}


def summary(info: dict[str, Any], end: dict[str, Any] | None = None) -> str:
    """One line for the printed tables: the cache at the start of the run (``info``) and, if it changed by the end
    (``end``), that too."""
    if end is not None and end["persistent_cache"] != info["persistent_cache"]:
        return (f"{summary(info)}; CHANGED during the run (the library turned it on or off), at the end: "
                f"{summary(end)}")
    if info["persistent_cache"]:
        return (f"persistent compilation cache ON ({info['cache_dir']}): first calls may read compiled programs "
                "from earlier runs")
    why = []
    if info["SMPLX_JAX_CACHE"] is not None:
        why.append(f"SMPLX_JAX_CACHE={info['SMPLX_JAX_CACHE']}")
    if not info["jax_enable_compilation_cache"]:
        why.append("jax_enable_compilation_cache=False")
    if not info["jax_compilation_cache_dir"]:
        why.append("no jax_compilation_cache_dir")
    return f"persistent compilation cache off ({', '.join(why)}): first calls are cold compiles"
