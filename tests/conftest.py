"""Test configuration: JAX runs strictly (rank promotion raises), float64 available per test.

The CPU fusion-emitter flag is set by importing jaxcollide before jax computes anything.
"""

import jax
import pytest

import jaxcollide  # noqa: F401  (sets XLA_FLAGS before the backend starts)

jax.config.update("jax_numpy_rank_promotion", "raise")


@pytest.fixture
def x64():
    """Run a test in float64 (precision under test), restoring the previous setting after."""
    prev = jax.config.jax_enable_x64
    jax.config.update("jax_enable_x64", True)
    try:
        yield
    finally:
        jax.config.update("jax_enable_x64", prev)
