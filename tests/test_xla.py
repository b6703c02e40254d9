"""The process-wide settings of jaxcollide.xla that are not XLA flags."""

import os
import subprocess
import sys
import textwrap

import pytest

from jaxcollide import xla

# A fresh process per setting: glibc's allocator settings stay for the life of a process.
_PROBE = textwrap.dedent(
    """
    import resource, sys
    import jax, jax.numpy as jnp
    import jaxcollide
    if sys.argv[1] == "retain":
        assert jaxcollide.retain_freed_memory()
    f = jax.jit(lambda x: x * 2.0 + 1.0).lower(jnp.zeros(1 << 23)).compile()
    x = jnp.ones(1 << 23)
    for _ in range(3):
        f(x).block_until_ready()
    faults = []
    for _ in range(7):
        r0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
        f(x).block_until_ready()
        faults.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - r0)
    print(*faults)
    """
)


def _faults(retain: bool) -> list[int]:
    """Minor page faults of each of seven warm calls in a fresh process."""
    arg = "retain" if retain else "default"
    out = subprocess.run(
        [sys.executable, "-c", _PROBE, arg], capture_output=True, text=True, check=True
    )
    return [int(x) for x in out.stdout.split()[-7:]]


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt: Linux only")
def test_retained_memory_spares_the_page_faults_of_each_call():
    """Each call's 32 MiB result lands on the pages the previous one freed: with the allocator
    left alone (importing jaxcollide does not touch it), every call maps fresh pages (8,192
    faults of 4 KiB per call). Opted in, the heap may still grow once (a clean-clone CI run saw
    one call of seven fault its 8,192 pages), so the typical call is what is asserted."""
    retained, glibc = _faults(retain=True), _faults(retain=False)
    assert min(glibc) > 4000, glibc
    assert sorted(retained)[3] < 1000, retained


def test_import_leaves_the_allocator_alone():
    """Importing jaxcollide applies no allocator setting: the opt-in is explicit."""
    probe = (
        "import jaxcollide, jaxcollide.xla as x, unittest.mock as m\n"
        "with m.patch.object(x, 'retain_freed_memory') as r:\n"
        "    import importlib; importlib.reload(jaxcollide)\n"
        "print(r.call_count)"
    )
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    assert out.stdout.split()[-1] == "0"


def test_ynnpack_runs_matrix_products_only():
    """With jaxlib 0.10 the import sets YNNPACK to dots (and convolutions): a reduction over a
    trailing axis compiles to XLA's own kernels, a matrix product still to YNNPACK."""
    import jax
    import jax.numpy as jnp

    if not xla._jaxlib_version().startswith(xla._YNN_FLAG_SERIES):
        pytest.skip("the YNNPACK flag is set for jaxlib 0.10 only")
    assert xla.YNN_FLAG in os.environ["XLA_FLAGS"]
    reduce_hlo = jax.jit(lambda x: jnp.min(x, axis=-1)).lower(jnp.ones((4096, 12))).compile()
    assert "kind=kCustom" not in reduce_hlo.as_text()
    dot_hlo = jax.jit(lambda x: x @ x).lower(jnp.ones((256, 256))).compile()
    assert "kind=kCustom" in dot_hlo.as_text()


def test_import_turns_the_cache_on_unless_told_not_to(tmp_path):
    """Importing jaxcollide turns JAX's persistent compilation cache on in the default place;
    JAXCOLLIDE_NO_CACHE leaves it off; an explicit path replaces the import's default."""
    code = textwrap.dedent(
        """
        import sys, jax, jaxcollide
        print(jax.config.jax_compilation_cache_dir)
        if len(sys.argv) > 1:
            print(jaxcollide.enable_compilation_cache(sys.argv[1]))
        """
    )
    env = {k: v for k, v in os.environ.items() if not k.startswith(("JAXCOLLIDE_", "JAX_COMP"))}
    env["XDG_CACHE_HOME"] = str(tmp_path / "xdg")

    def run(extra_env, *args):
        out = subprocess.run(
            [sys.executable, "-c", code, *args],
            env={**env, **extra_env},
            capture_output=True,
            text=True,
            check=True,
        )
        return out.stdout.split()

    default = str(tmp_path / "xdg" / "jaxcollide" / "xla")
    assert run({}) == [default]
    assert run({"JAXCOLLIDE_NO_CACHE": "1"}) == ["None"]
    other = str(tmp_path / "other")
    assert run({}, other) == [default, other]


def test_an_optimisation_level_known_to_give_wrong_distances_is_warned_about():
    bad = "--xla_cpu_use_fusion_emitters=false --xla_backend_optimization_level=0"
    with pytest.warns(RuntimeWarning, match="optimization_level=0"):
        assert xla.warn_unsafe_flags(bad)
    for fine in ("", "--xla_backend_optimization_level=1", "--xla_backend_optimization_level=02"):
        assert not xla.warn_unsafe_flags(fine)
    # At import, from the environment, whatever JAXCOLLIDE_KEEP_XLA_FLAGS says.
    env = dict(os.environ, XLA_FLAGS=bad, JAXCOLLIDE_KEEP_XLA_FLAGS="1")
    out = subprocess.run(
        [sys.executable, "-W", "always", "-c", "import jaxcollide"],
        capture_output=True,
        text=True,
        env=env,
        check=True,
    )
    assert "optimization_level=0" in out.stderr


def test_transformed_in_jit_tells_where_a_nested_jit_costs_a_second_trace():
    """True for a tracer of grad or vmap inside an enclosing jit; False for jit's own tracers, for
    transformations without a jit around them, and for concrete arrays."""
    import jax
    import jax.numpy as jnp

    seen = []

    def f(x):
        seen.append(xla.transformed_in_jit(x))
        return jnp.sum(x**2)

    x = jnp.ones(3)
    jax.jit(f)(x)
    jax.jit(jax.grad(f))(x)
    jax.jit(jax.vmap(jax.grad(f)))(jnp.ones((2, 3)))
    jax.grad(f)(x)
    jax.vmap(f)(jnp.ones((2, 3)))
    assert seen == [False, True, True, False, False]
    assert not xla.transformed_in_jit(x, None, 1.0)
