"""Test configuration: float64 on, rank promotion raises, as in the house style."""
import jax

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_rank_promotion", "raise")
