"""Test configuration: JAX runs strictly (rank promotion raises), float64 available per test.

The CPU fusion-emitter flag is set by importing jaxcollide before jax computes anything.
"""

import os

# The command line's persistent compilation cache stays off in the suite (in-process CLI calls would
# switch it on for the whole worker and write to the home directory); test_cli turns it on in a
# subprocess with its own directory.
os.environ["JAXCOLLIDE_NO_CACHE"] = "1"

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
