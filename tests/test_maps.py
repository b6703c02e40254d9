"""Joint-space slices and workspace maps against an independent NumPy computation; npz, pictures, CLI.

The robot is the synthetic 3R arm of test_collision_matrix restricted to sphere-sphere pairs, whose
distances (centre distance minus radii) the test recomputes with its own forward kinematics.
"""

import os

import numpy as np
import pytest
from test_collision_matrix import POST, RING_C, RING_R, TARGET, numpy_points, synthetic_arm

from jaxcollide.cli import build_parser, main
from jaxcollide.maps import joint_slice, load_map, reach_bound, workspace_map
from jaxcollide.plot import plot_joint_slice, plot_workspace
from jaxcollide.sampling import sampler

# (moving sphere, its radius, base sphere centre, its radius) for every checked pair.
PAIRS = {
    ("target", "tip"): ("tip", TARGET, 0.05),
    ("hub", "tip"): ("tip", np.zeros(3), 0.3),
    ("stop", "tip"): ("tip", np.array([0.6, 0, 0.51]), 0.08),
    ("post", "tip"): ("tip", POST, 0.2),
    ("ring", "collar"): ("collar", RING_C, RING_R),
}


def sphere_robot():
    full = synthetic_arm()
    keep = {frozenset(p) for p in PAIRS}
    exclude = [p for p in full.pair_names if frozenset(p) not in keep]
    return synthetic_arm(exclude=exclude)


def numpy_distances(robot, q):
    """``(..., P)`` in ``robot.pair_names`` order, by the test's own FK."""
    tip, collar = numpy_points(q)
    pts = {"tip": tip, "collar": collar}
    out = []
    for a, b in robot.pair_names:
        key = (a, b) if (a, b) in PAIRS else (b, a)
        moving, c, r = PAIRS[key]
        out.append(np.linalg.norm(pts[moving] - c, axis=-1) - r - 0.05)
    return np.stack(out, axis=-1)


@pytest.fixture(scope="module")
def robot():
    r = sphere_robot()
    assert {frozenset(p) for p in r.pair_names} == {frozenset(p) for p in PAIRS}
    return r


@pytest.fixture(scope="module")
def sl(robot):
    return joint_slice(robot, (0, 1), res=(40, 30), q=[0.0, 0.0, 0.3], chunk=512)


def test_joint_slice_matches_numpy(robot, sl):
    assert sl.min_distance.shape == (40, 30)
    np.testing.assert_allclose(sl.axis0, np.linspace(-np.pi, np.pi, 40))
    np.testing.assert_allclose(sl.axis1, np.linspace(-np.pi, np.pi, 30))
    Q0, Q1 = np.meshgrid(sl.axis0, sl.axis1, indexing="ij")  # [i, j] = (axis0[i], axis1[j])
    q = np.stack([Q0, Q1, np.full_like(Q0, 0.3)], axis=-1)
    d = numpy_distances(robot, q)
    dmin = d.min(axis=-1)
    np.testing.assert_allclose(sl.min_distance, dmin, atol=2e-5)
    ds = np.sort(d, axis=-1)
    clear = ds[..., 1] - ds[..., 0] > 1e-4  # no near-tie
    np.testing.assert_array_equal(sl.closest_pair[clear], d.argmin(axis=-1)[clear])
    away = np.abs(dmin) > 1e-4
    np.testing.assert_array_equal(sl.in_collision[away], (dmin < 0)[away])
    assert sl.in_collision.any() and not sl.in_collision.all()  # the slice shows both
    assert sl.joint_names == ("j1", "j2")
    assert np.isnan(sl.abort_margin).all()


def test_joint_slice_thresholds_and_other_joints(robot):
    thr = np.linspace(0.01, 0.05, len(robot.pairs))
    m = joint_slice(robot, ("j3", "j1"), res=8, q=[0.0, -0.6, 0.0], thresholds=thr, chunk=512)
    Q0, Q1 = np.meshgrid(m.axis0, m.axis1, indexing="ij")
    q = np.stack([Q1, np.full_like(Q0, -0.6), Q0], axis=-1)  # first swept joint is j3
    d = numpy_distances(robot, q)
    np.testing.assert_allclose(m.min_distance, d.min(axis=-1), atol=2e-5)
    np.testing.assert_allclose(m.abort_margin, (d - thr).min(axis=-1), atol=2e-5)
    np.testing.assert_array_equal(m.joints, [2, 0])


def test_npz_round_trip_and_streaming(tmp_path, robot, sl):
    path = tmp_path / "slice.npz"
    sl.save(path)
    back = load_map(path)
    for f in ("min_distance", "closest_pair", "in_collision", "axis0", "axis1", "q", "joints"):
        np.testing.assert_array_equal(getattr(back, f), getattr(sl, f))
    assert back.robot_name == "synthetic" and back.joint_names == sl.joint_names
    with np.load(path) as z:  # plain arrays for other tools
        assert z["min_distance"].shape == (40, 30) and str(z["robot_name"]) == "synthetic"
    streamed = joint_slice(robot, (0, 1), res=(40, 30), q=[0.0, 0.0, 0.3], chunk=512,
                           out_dir=tmp_path / "run")  # fmt: skip
    assert os.path.exists(tmp_path / "run" / "min_distance.npy")
    np.testing.assert_array_equal(streamed.min_distance, sl.min_distance)
    np.testing.assert_array_equal(streamed.closest_pair, sl.closest_pair)


def test_workspace_map_matches_numpy(tmp_path, robot):
    n, res = 6000, 6
    w = workspace_map(robot, n, body="tip", point=[1, 0, 0], res=res, seed=5, chunk=512,
                      out_dir=tmp_path / "ws")  # fmt: skip
    q = np.asarray(sampler(robot, 5)(np.arange(n, dtype=np.int32)), np.float64)
    tip, _ = numpy_points(q)
    pos = np.load(tmp_path / "ws" / "position.npy")
    dmin = np.load(tmp_path / "ws" / "min_distance.npy")
    np.testing.assert_allclose(pos, tip, atol=1e-5)  # streamed per-sample data, independent FK
    np.testing.assert_allclose(dmin, numpy_distances(robot, q).min(axis=-1), atol=2e-5)
    R = reach_bound(robot, "tip", [1, 0, 0])
    assert R == pytest.approx(0.4 + 1.0 + 1.0)
    assert np.linalg.norm(tip, axis=-1).max() <= R and w.n_outside == 0
    # Re-bin the streamed float32 positions the same way: counts must agree exactly.
    lo = np.float32(w.edges_x[0])
    inv = np.float32(res / (w.edges_x[-1] - w.edges_x[0]))
    cell = np.clip(np.floor((pos - lo) * inv).astype(int), 0, res - 1)
    flat = np.ravel_multi_index(cell.T, (res,) * 3)
    count = np.bincount(flat, minlength=res**3).reshape((res,) * 3)
    np.testing.assert_array_equal(w.count, count)
    coll = np.bincount(flat, weights=dmin <= 0, minlength=res**3).reshape((res,) * 3)
    np.testing.assert_array_equal(w.collisions, coll)
    best = np.full(res**3, -np.inf)
    np.maximum.at(best, flat, dmin)
    best = best.reshape((res,) * 3)
    np.testing.assert_allclose(w.best_clearance[count > 0], best[count > 0], atol=1e-6)
    assert np.isnan(w.best_clearance[count == 0]).all()
    assert w.count.sum() == n and 0 < w.collisions.sum() < n
    path = tmp_path / "ws.npz"
    w.save(path)
    back = load_map(path)
    np.testing.assert_array_equal(back.count, w.count)
    assert back.body == "tip" and back.n_samples == n and back.seed == 5


def test_pictures(tmp_path, robot, sl):
    import matplotlib.image as mpimg

    thr = np.full(len(robot.pairs), 0.3)
    m = joint_slice(robot, (0, 1), res=(40, 30), q=[0.0, 0.0, 0.3], thresholds=thr, chunk=512)
    plot_joint_slice(m, tmp_path / "slice.png")
    w = workspace_map(robot, 2000, body="tip", point=[1, 0, 0], res=6, chunk=512)
    plot_workspace(w, tmp_path / "ws.png")
    for name in ("slice.png", "ws.png"):
        img = mpimg.imread(tmp_path / name)
        assert img.shape[0] > 300 and img.shape[1] > 600
        assert img[..., :3].std() > 0.05  # not blank


def test_bad_input(robot):
    with pytest.raises(ValueError, match="must differ"):
        joint_slice(robot, (1, 1))
    with pytest.raises(ValueError, match="out of range"):
        joint_slice(robot, (0, 3))
    with pytest.raises(ValueError, match="unknown joint 'j9'"):
        joint_slice(robot, (0, "j9"))
    with pytest.raises(ValueError, match="res"):
        joint_slice(robot, (0, 1), res=1)
    with pytest.raises(ValueError, match="q: expected 3"):
        joint_slice(robot, (0, 1), q=[0, 0])
    with pytest.raises(ValueError, match="thresholds"):
        joint_slice(robot, (0, 1), thresholds=[0.1])
    with pytest.raises(ValueError, match="unknown body 'nope'"):
        workspace_map(robot, 10, body="nope")
    with pytest.raises(ValueError, match="bounds"):
        workspace_map(robot, 10, bounds=[(0, 1), (0, 1), (1, 0)])


@pytest.fixture(scope="module")
def robot_toml(tmp_path_factory, robot):
    from jaxcollide.model_file import save_robot

    path = tmp_path_factory.mktemp("model") / "synthetic.toml"
    save_robot(robot, path)
    return str(path)


def test_cli_map_joints_npz(tmp_path, robot_toml, sl, capsys):
    out = tmp_path / "m.npz"
    rc = main(["map", "joints", "--robot", robot_toml, "--joints", "1,2", "--res", "40",
               "--at-deg", f"0,0,{np.degrees(0.3)}", "--out", str(out), "--quiet"])  # fmt: skip
    assert rc == 0
    with np.load(out) as z:
        assert z["min_distance"].shape == (40, 40)
        np.testing.assert_allclose(z["axis0"], np.linspace(-np.pi, np.pi, 40))
        np.testing.assert_allclose(z["q"], [0, 0, 0.3])
        Q0, Q1 = np.meshgrid(z["axis0"], z["axis1"], indexing="ij")
        q = np.stack([Q0, Q1, np.full_like(Q0, 0.3)], axis=-1)
        d = numpy_distances(sphere_robot(), q).min(axis=-1)
        np.testing.assert_allclose(z["min_distance"], d, atol=2e-5)
    assert "wrote" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("argv", "msg"),
    [
        (["map", "joints", "--joints", "3,9", "--out", "x.png"], "out of range 1 .. 7"),
        (["map", "joints", "--joints", "0,1", "--out", "x.png"], "out of range"),
        (["map", "joints", "--joints", "3,3", "--out", "x.png"], "must differ"),
        (["map", "joints", "--joints", "3,a", "--out", "x.png"], "cannot parse"),
        (["map", "joints", "--joints", "3,4", "--out", "x.jpg"], ".npz, .png"),
        (["map", "joints", "--joints", "3,4", "--res", "1", "--out", "x.png"], "must be >= 2"),
        (["map", "joints", "--joints", "3,4", "--res", "100000", "--out", "x.png"], "<= 8192"),
        (
            ["map", "joints", "--joints", "3,4", "--method", "auto", "--out", "x.png"],
            "invalid choice",
        ),
        (["map", "workspace", "--res", "1000", "--out", "x.png"], "<= 256"),
        (["map", "joints", "--joints", "3,4", "--at-deg", "1,2", "--out", "x.png"], "7 joints"),
        (["map", "joints", "--joints", "3,4", "--out", "/no/such/dir/x.png"], "does not exist"),
        (["map", "joints", "--robot", "nope", "--joints", "3,4", "--out", "x.png"], "nope"),
        (["map", "workspace", "--body", "L99", "--out", "x.png"], "unknown body 'L99'"),
        (["map", "workspace", "--samples", "0", "--out", "x.png"], "must be >= 1"),
        (["map", "workspace", "--point", "1,2", "--out", "x.png"], "--point"),
        (["map", "frobnicate"], "invalid choice"),
        (["acm", "--samples", "abc"], "cannot parse"),
        (["acm", "--always", "2"], "--always"),
        (["acm", "--robot", "/no/such/file.toml"], "file.toml"),
        (["acm", "--srdf", "a.srdf", "--audit", "b.srdf"], "acm audits one SRDF"),
        (["acm", "--default-deg", "1,2"], "the robot has 7 joints"),
        (["acm", "--out", "/no/such/dir/x.srdf"], "does not exist"),
    ],
)
def test_cli_bad_arguments(argv, msg, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and msg in err, err


def test_cli_maps_default_to_exact_distances():
    """``--method exact`` unless ``--method lower`` is asked for (the capsule lower bound)."""
    p = build_parser()
    assert p.parse_args(["map", "joints", "--joints", "1,2", "--out", "m.png"]).method == "exact"
    assert p.parse_args(["map", "workspace", "--out", "w.png"]).method == "exact"
    args = p.parse_args(["map", "workspace", "--method", "lower", "--out", "w.png"])
    assert args.method == "lower"


def test_cli_acm_writes_srdf(tmp_path, robot_toml, capsys):
    out = tmp_path / "arm.srdf"
    rc = main(["acm", "--robot", robot_toml, "--samples", "2000", "--clearance", "0",
               "--no-adversarial", "--out", str(out), "--quiet"])  # fmt: skip
    assert rc == 0
    text = capsys.readouterr().out
    assert "hub-knuckle" in text and "Always" in text
    from jaxcollide.collision_matrix import read_srdf_disabled

    disabled = {frozenset(p[:2]): p[2] for p in read_srdf_disabled(out)}
    assert disabled[frozenset(("hub", "knuckle"))] == "Always"
    assert disabled[frozenset(("post", "tip"))] == "Never"
    assert frozenset(("hub", "upper")) not in disabled  # collides sometimes: checked
    # Read back through --srdf of any subcommand: the disabled pairs are not checked.
    from jaxcollide.cli.args import load_robot_from_args

    args = build_parser().parse_args(
        ["check", "--robot", robot_toml, "--srdf", str(out), "--rad", "0"]
    )
    robot = load_robot_from_args(args)
    names = {frozenset(p) for p in robot.pair_names}
    assert names and not names & set(disabled)
    assert names <= {frozenset(p) for p in sphere_robot().pair_names}
