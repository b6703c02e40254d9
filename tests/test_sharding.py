"""Chunked, sharded and streamed evaluation (jaxcollide.sharding) against direct NumPy computation."""

import json
import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxcollide.sharding import NpyWriter, batch_mesh, map_chunks

KEY = jax.random.key(7)


def _sample(i):
    return jax.random.uniform(jax.random.fold_in(KEY, i), (3,), minval=-1.0, maxval=1.0)


def _fn(idx, valid):
    x = jax.vmap(_sample)(idx)
    s = jnp.sum(x * x, axis=-1)
    partial = {
        "count": jnp.sum(valid.astype(jnp.int32)),
        "lo": jnp.min(jnp.where(valid, s, jnp.inf)),
        "lo_idx": idx[jnp.argmin(jnp.where(valid, s, jnp.inf))],
        "hi": jnp.max(jnp.where(valid[:, None], x, -jnp.inf), axis=0),
        "hist": jnp.zeros(5, jnp.int32)
        .at[jnp.clip((s * 5 / 3).astype(jnp.int32), 0, 4)]
        .add(valid.astype(jnp.int32)),
    }
    return {"x": x, "s": s}, partial


RED = {"count": "sum", "lo": "min", "lo_idx": "argmin:lo", "hi": "max", "hist": "sum"}
N = 1003


@pytest.fixture(scope="module")
def direct():
    x = np.asarray(jax.vmap(_sample)(jnp.arange(N, dtype=jnp.int32)))
    s = np.sum(x.astype(np.float64) ** 2, axis=-1)
    return x, s


@pytest.mark.parametrize("chunk", [1003, 256, 100])
def test_chunks_match_direct_evaluation(direct, chunk):
    x, s = direct
    r = map_chunks(_fn, N, chunk=chunk, reductions=RED)
    np.testing.assert_array_equal(r.per_config["x"], x)  # same keys per index: bit-identical
    np.testing.assert_allclose(r.per_config["s"], s, rtol=1e-6)
    assert int(r.reduced["count"]) == N
    np.testing.assert_allclose(r.reduced["lo"], s.min(), rtol=1e-6)
    assert int(r.reduced["lo_idx"]) == int(np.argmin(s))
    np.testing.assert_array_equal(r.reduced["hi"], x.max(axis=0))
    want = np.bincount(np.clip((s * 5 / 3).astype(int), 0, 4), minlength=5)
    # float32 vs float64 binning may differ for values on a bin edge: allow one move.
    assert np.abs(r.reduced["hist"] - want).sum() <= 2
    assert r.reduced["hist"].sum() == N


def test_streaming_to_disk_matches_memory(tmp_path, direct):
    x, _ = direct
    r = map_chunks(_fn, N, chunk=128, reductions=RED, out_dir=tmp_path / "run")
    assert isinstance(r.per_config["x"], np.memmap)
    np.testing.assert_array_equal(np.load(tmp_path / "run" / "x.npy"), x)
    assert int(r.reduced["count"]) == N


def test_reductions_only_keeps_nothing(direct):
    r = map_chunks(_fn, N, chunk=300, reductions=RED, keep=False)
    assert r.per_config == {}
    assert int(r.reduced["count"]) == N


def test_single_device_mesh_same_result(direct):
    x, _ = direct
    r = map_chunks(_fn, N, chunk=256, reductions=RED, mesh=batch_mesh())
    np.testing.assert_array_equal(r.per_config["x"], x)


def test_bad_arguments():
    with pytest.raises(ValueError, match="n must be"):
        map_chunks(_fn, 0, reductions=RED)
    with pytest.raises(ValueError, match="reduction for 'lo'"):
        map_chunks(_fn, 10, reductions={**RED, "lo": "mean"})
    with pytest.raises(ValueError, match="needs 'hi' reduced by 'min'"):
        map_chunks(_fn, 10, reductions={**RED, "lo_idx": "argmin:hi"})
    with pytest.raises(ValueError, match="no reduction given"):
        map_chunks(_fn, 10, reductions={"count": "sum"})
    with pytest.raises(ValueError, match="chunk must be"):
        map_chunks(_fn, 10, chunk=0, reductions=RED)


def test_npy_writer_checks_row_count(tmp_path):
    w = NpyWriter(tmp_path / "a.npy", 4, (2,), np.float32)
    w.write(np.ones((3, 2)))
    with pytest.raises(ValueError, match="more than 4 rows"):
        w.write(np.ones((2, 2)))
    with pytest.raises(ValueError, match="row shape"):
        w.write(np.ones((1, 3)))
    with pytest.raises(ValueError, match="3 rows written, expected 4"):
        w.close()


# One subprocess with four host devices runs both sharded computations below (one interpreter
# start and JAX initialisation for the two tests that compare with it).
_SHARDED_SCRIPT = textwrap.dedent(
    """
    import json, sys
    import numpy as np
    import jaxcollide  # noqa: F401  (XLA flags first)
    import jax
    sys.path.insert(0, {tests!r})
    import test_sharding as t
    from test_collision_matrix import synthetic_arm
    from jaxcollide.collision_matrix import collision_matrix
    from jaxcollide.maps import joint_slice, workspace_map
    from jaxcollide.sharding import batch_mesh, map_chunks
    mesh = batch_mesh()
    r = map_chunks(t._fn, t.N, chunk=250, reductions=t.RED, mesh=mesh)  # 250 -> 252 on 4 devices
    chunks = {{"x": r.per_config["x"].tolist(), "hist": r.reduced["hist"].tolist(),
              "lo": float(r.reduced["lo"]), "lo_idx": int(r.reduced["lo_idx"])}}
    r = synthetic_arm()
    s = joint_slice(r, (0, 2), res=(20, 18), q=[0.0, 0.3, 0.0], chunk=128, mesh=mesh)
    w = workspace_map(r, 3000, body="tip", res=5, seed=2, chunk=512, mesh=mesh)
    m = collision_matrix(r, n_samples=3000, seed=4, clearance=0.0, adversarial=False, chunk=512,
                         mesh=mesh)
    maps = {{"slice": s.min_distance.tolist(), "closest": s.closest_pair.tolist(),
            "count": w.count.tolist(), "best": np.nan_to_num(w.best_clearance, nan=-9).tolist(),
            "fraction": np.nan_to_num(m.fraction, nan=-9).tolist(),
            "min_d": np.nan_to_num(m.min_distance, nan=-9).tolist(), "reason": m.reason}}
    print(json.dumps({{"devices": len(jax.devices()), "chunks": chunks, "maps": maps}}))
    """
)


@pytest.fixture(scope="module")
def four_devices():
    """The sharded results of :data:`_SHARDED_SCRIPT`, computed on four host devices."""
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4")
    env.pop("JAXCOLLIDE_KEEP_XLA_FLAGS", None)
    script = _SHARDED_SCRIPT.format(tests=os.path.dirname(__file__))
    out = subprocess.run(
        [sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 0, out.stderr
    res = json.loads(out.stdout.strip().splitlines()[-1])
    assert res["devices"] == 4
    return res


def test_sharded_on_four_host_devices_matches_single_device(direct, four_devices):
    x, _ = direct
    single = map_chunks(_fn, N, chunk=256, reductions=RED)
    res = four_devices["chunks"]
    np.testing.assert_array_equal(np.asarray(res["x"], np.float32), x)
    np.testing.assert_array_equal(res["hist"], single.reduced["hist"])
    assert res["lo"] == float(single.reduced["lo"])
    assert res["lo_idx"] == int(single.reduced["lo_idx"])


def test_sharded_maps_and_matrix_match_single_device(four_devices):
    from test_collision_matrix import synthetic_arm

    from jaxcollide.collision_matrix import collision_matrix
    from jaxcollide.maps import joint_slice, workspace_map

    r = synthetic_arm()
    s = joint_slice(r, (0, 2), res=(20, 18), q=[0.0, 0.3, 0.0], chunk=128)
    w = workspace_map(r, 3000, body="tip", res=5, seed=2, chunk=512)
    m = collision_matrix(r, n_samples=3000, seed=4, clearance=0.0, adversarial=False, chunk=512)
    res = four_devices["maps"]
    # Same configurations (made from indices), same kernels: equal up to float32 reduction order.
    np.testing.assert_allclose(res["slice"], s.min_distance, atol=1e-6)
    np.testing.assert_array_equal(res["closest"], s.closest_pair)
    np.testing.assert_array_equal(res["count"], w.count)
    np.testing.assert_allclose(res["best"], np.nan_to_num(w.best_clearance, nan=-9), atol=1e-6)
    np.testing.assert_array_equal(res["fraction"], np.nan_to_num(m.fraction, nan=-9))
    np.testing.assert_allclose(res["min_d"], np.nan_to_num(m.min_distance, nan=-9), atol=1e-6)
    assert res["reason"] == m.reason
