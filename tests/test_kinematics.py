"""Forward kinematics against plain NumPy DH products and against pinocchio (float64, 1e-9)."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial.transform import Rotation

from jaxcollide.kinematics import (
    Joint,
    Kinematics,
    base_pose_matrix,
    fk,
    from_dh,
    joint_axes_world,
    matrix_rpy,
    rpy_matrix,
    transform,
)

# The paper arm's reconstructed standard DH table (d, a, alpha, offset), metres / radians.
D = [0.6, 0.5, 0.5, 0.1, 0.5, 0.5, 0.6]
A = [0.0, 0.0, 5.0, 5.0, 0.0, 0.0, 0.0]
ALPHA = np.radians([90, 90, 0, 0, -90, 90, 0])
OFFSET = np.radians([-90, 0, 0, -90, -90, -90, 0])
ROWS = [dict(d=D[i], a=A[i], alpha=ALPHA[i], offset=OFFSET[i]) for i in range(7)]


def textbook_standard(theta, d, a, alpha):
    """Standard DH link matrix, written out entry by entry (Spong's form)."""
    ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
    return np.array(
        [
            [ct, -st * ca, st * sa, a * ct],
            [st, ct * ca, -ct * sa, a * st],
            [0, sa, ca, d],
            [0, 0, 0, 1],
        ]
    )


def textbook_modified(theta, d, a_prev, alpha_prev):
    """Modified (Craig) DH link matrix, written out entry by entry (Craig eq. 3.6)."""
    ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha_prev), np.sin(alpha_prev)
    return np.array(
        [
            [ct, -st, 0, a_prev],
            [st * ca, ct * ca, -sa, -sa * d],
            [st * sa, ct * sa, ca, ca * d],
            [0, 0, 0, 1],
        ]
    )


@pytest.fixture(scope="module")
def qs():
    return np.random.default_rng(0).uniform(-math.pi, math.pi, size=(50, 7))


@pytest.mark.parametrize("convention", ["standard", "modified"])
def test_dh_matches_textbook_products(x64, qs, convention):
    kin = from_dh(ROWS, convention)
    Ts = np.asarray(jax.jit(lambda q: fk(kin, q))(jnp.asarray(qs)))
    assert Ts.dtype == np.float64
    link = textbook_standard if convention == "standard" else textbook_modified
    for q, T_frames in zip(qs, Ts, strict=True):
        T = np.eye(4)
        for i in range(7):
            T = T @ link(q[i] + OFFSET[i], D[i], A[i], ALPHA[i])
            np.testing.assert_allclose(T_frames[kin.frame_index(f"O{i + 1}")], T, atol=1e-9)


def _pin_dh(convention):
    """The same arm built with pinocchio's own API (joints RZ, frames O_i)."""
    model = pin.Model()
    parent, prev_fixed = 0, pin.SE3.Identity()
    for i in range(7):
        fixed = pin.SE3(pin.utils.rotate("x", ALPHA[i]), np.array([A[i], 0, 0]))
        if convention == "standard":
            # joint i turns O_{i-1} about z_{i-1}; O_i = turned * Tz(d) Tx(a) Rx(alpha)
            placement = prev_fixed
            prev_fixed = pin.SE3(np.eye(3), np.array([0, 0, D[i]])) * fixed
            frame_placement = prev_fixed
        else:
            # O_i = O_{i-1} Rx(alpha) Tx(a) Tz(d) Rz(theta): joint frame is O_i
            placement = fixed * pin.SE3(np.eye(3), np.array([0, 0, D[i]]))
            frame_placement = pin.SE3.Identity()
        parent = model.addJoint(parent, pin.JointModelRZ(), placement, f"q{i + 1}")
        model.addFrame(pin.Frame(f"O{i + 1}", parent, frame_placement, pin.FrameType.OP_FRAME))
    return model


@pytest.mark.parametrize("convention", ["standard", "modified"])
def test_dh_matches_pinocchio(x64, qs, convention):
    kin = from_dh(ROWS, convention)
    model = _pin_dh(convention)
    data = model.createData()
    Ts = np.asarray(fk(kin, jnp.asarray(qs)))
    for q, T_frames in zip(qs, Ts, strict=True):
        pin.framesForwardKinematics(model, data, q + OFFSET)
        for i in range(7):
            ref = data.oMf[model.getFrameId(f"O{i + 1}")].homogeneous
            np.testing.assert_allclose(T_frames[kin.frame_index(f"O{i + 1}")], ref, atol=1e-9)


def _random_tree(rng):
    """A branching tree with revolute, prismatic, continuous and fixed joints, random origins."""
    spec = [  # name, type, parent, child
        ("j1", "revolute", "base", "a"),
        ("j2", "prismatic", "a", "b"),
        ("f1", "fixed", "b", "b_tool"),
        ("j3", "continuous", "b_tool", "c"),
        ("j4", "revolute", "a", "d"),  # second branch off frame a
        ("j5", "prismatic", "d", "e"),
    ]
    joints = []
    for name, jtype, parent, child in spec:
        origin = transform(rng.normal(size=3), rng.uniform(-math.pi, math.pi, size=3))
        axis = rng.normal(size=3)
        limited = jtype in ("revolute", "prismatic")
        joints.append(
            Joint(
                name, jtype, parent, child, origin, axis=axis,
                offset=float(rng.normal()) if jtype != "fixed" else 0.0,
                lower=-2.0 if limited else -math.inf, upper=2.0 if limited else math.inf,
                velocity=1.5,
            )
        )  # fmt: skip
    # Give them out of order: the tree sorts parents before children, q keeps the given order.
    order = [4, 0, 5, 2, 1, 3]
    return Kinematics([joints[k] for k in order], base="base"), joints


def _pin_tree(joints):
    model = pin.Model()
    ids = {"base": (0, pin.SE3.Identity())}  # frame -> (pinocchio joint id, placement in it)
    for j in joints:
        pj, M = ids[j.parent]
        origin = M * pin.SE3(j.origin[:3, :3], j.origin[:3, 3])
        if j.type == "fixed":
            ids[j.child] = (pj, origin)
            continue
        if j.type == "prismatic":
            jm = pin.JointModelPrismaticUnaligned(j.axis)
        else:
            jm = pin.JointModelRevoluteUnaligned(j.axis)
        ids[j.child] = (model.addJoint(pj, jm, origin, j.name), pin.SE3.Identity())
    return model, ids


def test_tree_matches_pinocchio(x64):
    rng = np.random.default_rng(1)
    kin, joints = _random_tree(rng)
    assert kin.joint_names == ("j4", "j1", "j5", "j2", "j3")
    assert kin.frame_names[0] == "base" and kin.dof == 5
    model, ids = _pin_tree(joints)
    data = model.createData()
    qs = rng.uniform(-2, 2, size=(30, 5))
    base = np.concatenate([rng.normal(size=(30, 3)), Rotation.random(30, rng).as_quat()], -1)
    base = base[:, [0, 1, 2, 6, 3, 4, 5]]  # scipy is (x, y, z, w); we take (w, x, y, z)
    Ts = np.asarray(fk(kin, jnp.asarray(qs), jnp.asarray(base)))
    for n in range(30):
        q_by_name = dict(zip(kin.joint_names, qs[n], strict=True))
        # pinocchio's joint order is the tree order; its q is the angle including the offset.
        q_pin = np.array([q_by_name[j.name] + j.offset for j in joints if j.movable])
        pin.forwardKinematics(model, data, q_pin)
        T_world_base = np.eye(4)
        T_world_base[:3, :3] = Rotation.from_quat(base[n, [4, 5, 6, 3]]).as_matrix()
        T_world_base[:3, 3] = base[n, :3]
        for frame, (pj, M) in ids.items():
            ref = T_world_base @ (data.oMi[pj] * M).homogeneous
            np.testing.assert_allclose(Ts[n, kin.frame_index(frame)], ref, atol=1e-9)


def test_base_pose_forms_agree_and_broadcast(x64):
    kin = from_dh(ROWS)
    rng = np.random.default_rng(2)
    pose = np.concatenate(
        [rng.normal(size=3), Rotation.random(random_state=rng).as_quat()[[3, 0, 1, 2]]]
    )
    T = np.asarray(base_pose_matrix(pose))
    q = rng.normal(size=(4, 3, 7))
    a = fk(kin, q, pose)  # one base pose for the whole (4, 3) batch
    b = fk(kin, q, T)
    c = fk(kin, q)
    assert a.shape == (4, 3, 15, 4, 4)
    np.testing.assert_allclose(a, b, atol=1e-12)
    np.testing.assert_allclose(a, T @ np.asarray(c), atol=1e-12)
    # Batched base poses broadcast against q's batch axes.
    poses = np.broadcast_to(pose, (3, 7))
    assert fk(kin, q, poses).shape == (4, 3, 15, 4, 4)


def test_bad_input_raises():
    kin = from_dh(ROWS)
    with pytest.raises(ValueError, match=r"q: expected shape \(\.\.\., 7\)"):
        fk(kin, np.zeros(6))
    with pytest.raises(ValueError, match="unit norm"):
        fk(kin, np.zeros(7), [0, 0, 0, 1.0, 0.5, 0, 0])
    with pytest.raises(ValueError, match="base_pose: expected shape"):
        fk(kin, np.zeros(7), np.zeros(6))
    with pytest.raises(ValueError, match="not a rigid transform"):
        fk(kin, np.zeros(7), 2 * np.eye(4))
    with pytest.raises(ValueError, match="unknown joint type 'ball'"):
        Joint("j", "ball", "a", "b")
    with pytest.raises(ValueError, match="'j': axis has zero length"):
        Joint("j", "revolute", "a", "b", axis=[0, 0, 0], lower=-1, upper=1)
    with pytest.raises(ValueError, match=r"lower limit 1\.0 > upper limit -1\.0"):
        Joint("j", "revolute", "a", "b", lower=1, upper=-1)
    with pytest.raises(ValueError, match="velocity limit must be > 0"):
        Joint("j", "revolute", "a", "b", velocity=0)
    with pytest.raises(ValueError, match="unknown parent frame 'nowhere'"):
        Kinematics([Joint("j", "fixed", "nowhere", "b")], base="base")
    loop = [Joint("j1", "fixed", "a", "b"), Joint("j2", "fixed", "b", "a")]
    with pytest.raises(ValueError, match="loop"):
        Kinematics([Joint("j0", "fixed", "base", "c"), *loop], base="base")
    with pytest.raises(ValueError, match="frame 'b' is already the child"):
        Kinematics([Joint("j1", "fixed", "base", "b"), Joint("j2", "fixed", "base", "b")])
    with pytest.raises(ValueError, match="convention"):
        from_dh(ROWS, "craig")
    with pytest.raises(ValueError, match="DH row 2: missing"):
        from_dh([ROWS[0], {"d": 1.0}])


def test_nan_in_nan_out():
    kin = from_dh(ROWS)
    q = jnp.zeros(7).at[3].set(jnp.nan)
    Ts = np.asarray(fk(kin, q))
    assert np.all(np.isfinite(Ts[: kin.frame_index("O3") + 1]))
    assert np.isnan(Ts[kin.frame_index("O4")]).any()


def test_grad_matches_finite_differences(x64):
    kin = from_dh(ROWS)
    q0 = jnp.asarray(np.random.default_rng(3).uniform(-2, 2, 7))
    w = jnp.asarray(np.random.default_rng(4).normal(size=(4, 4)))

    @jax.jit  # one program for the 14 evaluations below, not each operation dispatched alone
    def f(q):
        return jnp.sum(fk(kin, q, jnp.array([0.1, 0.2, 0.3, 1.0, 0.0, 0.0, 0.0]))[-1] * w)

    g = jax.grad(f)(q0)
    h = 1e-6
    fd = [(f(q0.at[i].add(h)) - f(q0.at[i].add(-h))) / (2 * h) for i in range(7)]
    np.testing.assert_allclose(g, fd, rtol=1e-6, atol=1e-8)
    # vmap over q agrees with the batched call
    qb = jnp.stack([q0, q0 + 0.1])
    np.testing.assert_allclose(jax.vmap(lambda q: fk(kin, q))(qb), fk(kin, qb), atol=1e-12)


def test_joint_axes_world(x64):
    kin = from_dh(ROWS)
    q = np.random.default_rng(5).normal(size=7)
    Ts = fk(kin, q)
    points, dirs = joint_axes_world(kin, Ts)
    # Standard DH: joint i turns about z_{i-1} through O_{i-1}.
    for i in range(7):
        T_prev = np.asarray(Ts[kin.frame_index(f"O{i}")])
        np.testing.assert_allclose(points[i], T_prev[:3, 3], atol=1e-12)
        np.testing.assert_allclose(dirs[i], T_prev[:3, 2], atol=1e-12)


def test_rpy_round_trip():
    rng = np.random.default_rng(6)
    for rpy in rng.uniform(-3, 3, size=(20, 3)):
        R = rpy_matrix(rpy)
        ref = Rotation.from_euler("xyz", rpy).as_matrix()  # extrinsic x, y, z = URDF rpy
        np.testing.assert_allclose(R, ref, atol=1e-12)
        np.testing.assert_allclose(rpy_matrix(matrix_rpy(R)), R, atol=1e-12)


def test_fk_matches_the_entries_the_checks_use():
    """fk (one materialised array per frame) and fk_entries (the expressions the collision checks
    place their shapes with) are two codings of the same products: equal to float32 rounding, on
    a tree of revolute, prismatic and fixed joints with a batched base pose and a 2-D batch; an
    empty batch gives an empty result."""
    from jaxcollide.kinematics import fk_entries, prepare

    rng = np.random.default_rng(4)
    kin, _ = _random_tree(rng)
    q = rng.uniform(-2, 2, size=(3, 4, kin.dof)).astype(np.float32)
    base = np.concatenate([rng.normal(size=(4, 3)), Rotation.random(4, rng).as_quat()], -1)
    base = base[:, [0, 1, 2, 6, 3, 4, 5]].astype(np.float32)
    got = np.asarray(jax.jit(lambda q, b: fk(kin, q, b))(q, base))
    qq, T, batch = prepare(kin, q, base)
    for f, (R, t) in enumerate(fk_entries(kin, qq, T)):
        want = np.zeros((*batch, 3, 4), np.float32)
        for i in range(3):
            for j in range(3):
                want[..., i, j] = R[i][j]
            want[..., i, 3] = t[i]
        np.testing.assert_allclose(got[..., f, :3, :], want, atol=2e-6)
    np.testing.assert_array_equal(
        got[..., 3, :], np.broadcast_to([0, 0, 0, 1], (3, 4, len(got[0, 0]), 4))
    )
    assert fk(kin, np.zeros((0, kin.dof), np.float32)).shape == (0, len(kin.frame_names), 4, 4)


def test_large_batch_blocks_match_small_batches():
    """A batch above the block size runs block by block, the last block overlapping the one before
    it: the same values, bit for bit, as small batches of the same configurations (here with a
    per-configuration base pose), and the same gradient (here without one)."""
    from jaxcollide.kinematics import _FK_BLOCK

    rng = np.random.default_rng(9)
    kin, _ = _random_tree(rng)
    n = _FK_BLOCK + 8  # two halves of one shape: one small-batch program each
    half = n // 2
    q = rng.uniform(-2, 2, size=(n, kin.dof)).astype(np.float32)
    base = np.concatenate([rng.normal(size=(n, 3)), Rotation.random(n, rng).as_quat()], -1)
    base = base[:, [0, 1, 2, 6, 3, 4, 5]].astype(np.float32)
    f = jax.jit(lambda q, b: fk(kin, q, b))
    want = np.concatenate(
        [np.asarray(f(q[:half], base[:half])), np.asarray(f(q[half:], base[half:]))]
    )
    np.testing.assert_array_equal(np.asarray(f(q, base)), want)
    w = jnp.asarray(rng.normal(size=(1, len(kin.frame_names), 4, 4)), jnp.float32)
    grad = jax.jit(jax.grad(lambda q: jnp.sum(fk(kin, q) * w)))
    want = np.concatenate([np.asarray(grad(q[:half])), np.asarray(grad(q[half:]))])
    np.testing.assert_allclose(np.asarray(grad(q)), want, rtol=1e-6, atol=1e-6)
