"""Test configuration: JAX runs strictly (rank promotion raises), float64 available per test, and
compiled programs are shared.

Most of the suite's time is XLA compilation, so programs are shared three ways:

* the robots the tests use are session fixtures (``paper`` is the preset object that the command
  line's in-process calls load too), and the jit caches are keyed on the robot object;
* tests reuse a few batch shapes, so a program compiled for one test serves the next;
* JAX's persistent compilation cache is on, in a directory made fresh for each run of the suite and
  shared by its xdist workers: a program one worker compiled, the other loads instead of compiling
  it again. Each run starts empty, so nothing carries over between runs (or into CI).

The CPU fusion-emitter flag is set by importing jaxcollide before jax computes anything.
"""

import os
import shutil
import tempfile

# The command line's own default cache (in the home directory) stays off in the suite: in-process
# CLI calls use the suite's cache instead; test_cli exercises the default in a subprocess.
os.environ["JAXCOLLIDE_NO_CACHE"] = "1"

# The suite's cache directory: made by the controlling process (or the only one, without xdist)
# before the workers start, which inherit it through the environment.
_CACHE_ENV = "JAXCOLLIDE_TEST_XLA_CACHE"
if not os.environ.get(_CACHE_ENV):
    os.environ[_CACHE_ENV] = tempfile.mkdtemp(prefix="jaxcollide-tests-xla-")
    _OWNS_CACHE = True
else:
    _OWNS_CACHE = False

import jax  # noqa: E402
import pytest  # noqa: E402

jax.config.update("jax_numpy_rank_promotion", "raise")
jax.config.update("jax_compilation_cache_dir", os.environ[_CACHE_ENV])
# Programs worth sharing take longer than this to compile; smaller ones load no faster than they
# compile.
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)


def pytest_unconfigure(config):
    if _OWNS_CACHE and not hasattr(config, "workerinput"):
        shutil.rmtree(os.environ[_CACHE_ENV], ignore_errors=True)


@pytest.fixture
def x64():
    """Run a test in float64 (precision under test), restoring the previous setting after."""
    with jax.enable_x64(True):
        yield


@pytest.fixture(scope="session")
def paper():
    """The paper arm: the preset object itself (shared with the command line's in-process calls,
    so the two share compiled programs)."""
    from jaxcollide.model_file import load_preset

    return load_preset("paper")


@pytest.fixture(scope="session")
def panda():
    """example-robot-data's Panda (URDF + SRDF, mimic joints independent), one object for the
    session: the modules that use it share its compiled programs (jit caches are keyed on the
    robot object)."""
    from tests.test_realtime import load_panda

    return load_panda()
