"""Collision matrix (Adjacent / Default / Always / Never / Checked), the adversarial search and SRDF.

The synthetic arm is built so that every class is known by construction (a 3R arm, spheres and
capsules, whose distances the test recomputes with its own NumPy forward kinematics):

- ``hub`` (base) and ``knuckle`` (on the shoulder frame, on joint 1's axis): centres 0.4 m apart,
  radii 0.3 + 0.2: always in collision, at q = 0 too -> Default.
- ``collar`` (shoulder frame, on joint 2's axis, 0.3 m off joint 1's axis) traces a circle as q1 turns;
  ``ring`` (base) overlaps it except for |q1| < 0.1 rad -> Always (exact fraction 1 - 0.2 / 2π).
  ``collar``-``hub``: constant distance sqrt(0.3² + 0.4²) - 0.35 = 0.15 m -> Never (clearance 0).
- ``stop`` (base) overlaps ``upper`` at q = 0 only near it -> Default, rare elsewhere.
- ``target`` (base) sits 2.098 m from the shoulder, in the direction q1 = 2.2, q2 = -0.6; the tip
  sphere's centre reaches at most 2 m (arm straight), radii 0.05 + 0.05: the pair collides only in a
  region of joint space of measure ~1e-7 of the whole, with true minimum distance -0.002 m. Sampling
  10,000 configurations misses it; the adversarial search must find it.
- ``post`` (base, 5 m below) is out of reach of everything: Never, with exact minima (e.g. tip-post
  5.4 - 2 - 0.25 = 3.15 m, knuckle-post 5.4 - 0.4 = 5.0 m).
"""

import numpy as np
import pytest

import jaxcollide as jc
from jaxcollide.collision_matrix import (
    apply_disabled,
    collision_matrix,
    default_clearance,
    read_srdf_disabled,
    write_srdf,
)
from jaxcollide.geometry import Capsule, Sphere
from jaxcollide.kinematics import Joint, Kinematics, transform
from jaxcollide.robot import Body, Robot
from jaxcollide.sampling import sampler

S = np.array([0.0, 0.0, 0.4])  # shoulder (frame F2's origin, fixed for every q)
Q1_T, Q2_T = 2.2, -0.6  # direction of the target
EPS = 0.002  # how far the target is inside the tip's reach
TARGET = S + (2.0 + 0.1 - EPS) * np.array(
    [np.cos(Q1_T) * np.cos(Q2_T), np.sin(Q1_T) * np.cos(Q2_T), -np.sin(Q2_T)]
)
RING_C = np.array([0.0, -0.3, 0.4])
RING_R = np.sqrt(0.09 + 0.09 + 0.18 * np.cos(0.1)) - 0.05  # touches the collar at |q1| = 0.1
POST = np.array([0.0, 0.0, -5.0])


def synthetic_arm(exclude=()):
    lim = dict(lower=-np.pi, upper=np.pi, velocity=0.5)
    joints = [
        Joint("j1", "revolute", "B", "F1", transform(), [0, 0, 1], **lim),
        Joint("j2", "revolute", "F1", "F2", transform([0, 0, 0.4]), [0, 1, 0], **lim),
        Joint("j3", "revolute", "F2", "F3", transform([1.0, 0, 0]), [0, 1, 0], **lim),
    ]
    bodies = [
        Body("hub", "B", Sphere([0, 0, 0], 0.3)),
        Body("target", "B", Sphere(TARGET, 0.05)),
        Body("stop", "B", Sphere([0.6, 0, 0.51], 0.08)),
        Body("post", "B", Sphere(POST, 0.2)),
        Body("ring", "B", Sphere(RING_C, RING_R)),
        Body("turret", "F1", Capsule([0, 0, 0], [0, 0, 0.3], 0.08)),
        Body("knuckle", "F2", Sphere([0, 0, 0], 0.2)),
        Body("collar", "F2", Sphere([0, 0.3, 0], 0.05)),
        Body("upper", "F2", Capsule([0.3, 0, 0], [0.9, 0, 0], 0.05)),
        Body("fore", "F3", Capsule([0.15, 0, 0], [0.85, 0, 0], 0.05)),
        Body("tip", "F3", Sphere([1, 0, 0], 0.05)),
    ]
    return Robot(Kinematics(joints, base="B"), bodies, exclude=exclude, name="synthetic")


def _rz(a):
    c, s = np.cos(a), np.sin(a)
    z, o = np.zeros_like(a), np.ones_like(a)
    return np.stack(
        [np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2
    )


def _ry(a):
    c, s = np.cos(a), np.sin(a)
    z, o = np.zeros_like(a), np.ones_like(a)
    return np.stack(
        [np.stack([c, z, s], -1), np.stack([z, o, z], -1), np.stack([-s, z, c], -1)], -2
    )


def numpy_points(q):
    """Independent FK of the synthetic arm: world centres of tip and collar, ``(..., 3)`` each."""
    q = np.asarray(q, np.float64)
    R2 = _rz(q[..., 0]) @ _ry(q[..., 1])
    o3 = S + R2 @ np.array([1.0, 0, 0])
    tip = o3 + (R2 @ _ry(q[..., 2])) @ np.array([1.0, 0, 0])
    collar = S + R2 @ np.array([0, 0.3, 0])
    return tip, collar


N = 10_000
SEED = 3


@pytest.fixture(scope="module")
def arm():
    return synthetic_arm()


@pytest.fixture(scope="module")
def acm(arm):
    return collision_matrix(arm, n_samples=N, seed=SEED, clearance=0.0, n_seeds=16, steps=150)


@pytest.fixture(scope="module")
def samples(arm):
    return np.asarray(sampler(arm, SEED)(np.arange(N, dtype=np.int32)), np.float64)


def test_adjacent_pairs_by_construction(arm, acm):
    base = ["hub", "target", "stop", "post", "ring"]
    groups = [base, ["turret"], ["knuckle", "collar", "upper"], ["fore", "tip"]]
    want = set()
    for g, members in enumerate(groups):
        for h in (g, g + 1):  # same rigid body, or one joint apart
            if h >= len(groups):
                continue
            for a in members:
                for b in groups[h]:
                    if a != b:
                        want.add(frozenset((a, b)))
    got = {frozenset(p) for p, r in zip(acm.pair_names, acm.reason, strict=True) if r == "Adjacent"}
    assert got == want
    assert len(acm.pair_names) == 11 * 10 // 2


def test_always_and_the_default_pose(acm, samples):
    # Always: in collision in every sample (the default pose too).
    assert acm.reason_of("hub", "knuckle") == "Always"
    assert acm.fraction[acm.index("hub", "knuckle")] == 1.0
    np.testing.assert_allclose(acm.min_distance[acm.index("hub", "knuckle")], -0.1, atol=1e-6)
    # Overlapping at the default pose (q = 0, within the limits) but rarely elsewhere: checked,
    # and reported with its rate and deepest penetration (MoveIt's "Default" would disable it).
    k = acm.index("stop", "upper")
    assert acm.reason_of("stop", "upper") == "Checked"
    np.testing.assert_array_equal(acm.q_default, [0.0, 0.0, 0.0])
    assert acm.default_distance[k] < 0 and acm.overlaps_default(k) == "yes"
    assert 0 < acm.fraction[k] < 0.05
    (row,) = [r for r in acm.at_default() if r[:2] == ("stop", "upper")]
    assert row[2] == acm.fraction[k] and row[3] == acm.min_upper[k] < 0
    assert "stop-upper: in collision in" in acm.summary()
    # Always: the ring overlaps the collar except for |q1| < 0.1, so not at q = 0.
    k = acm.index("collar", "ring")
    assert acm.reason_of("collar", "ring") == "Always"
    assert acm.default_distance[k] > 0 and not acm.overlaps_default(k)
    _, collar = numpy_points(samples)
    d = np.linalg.norm(collar - RING_C, axis=-1) - RING_R - 0.05
    np.testing.assert_allclose(acm.fraction[k], np.mean(d < 0), atol=2.0 / N)  # same samples
    assert abs(acm.fraction[k] - (1 - 0.2 / (2 * np.pi))) < 0.01  # exact measure, 5 sigma
    np.testing.assert_allclose(acm.min_distance[k], d.min(), atol=1e-5)
    np.testing.assert_allclose(acm.min_upper[k], d.min(), atol=1e-5)  # exact: the same


def test_sampling_misses_the_tiny_region_and_the_search_finds_it(arm, acm, samples):
    k = acm.index("target", "tip")
    tip, _ = numpy_points(samples)
    d = np.linalg.norm(tip - TARGET, axis=-1) - 0.1
    assert d.min() > 0  # fact 1: 10,000 samples never touch (independent computation)
    np.testing.assert_allclose(acm.min_distance[k], d.min(), atol=1e-5)
    assert acm.fraction[k] == 0.0
    # Without the search it would be disabled as Never...
    plain = collision_matrix(arm, n_samples=N, seed=SEED, clearance=0.0, adversarial=False)
    assert plain.reason_of("target", "tip") == "Never"
    # ...fact 2: the search drives it into contact, flags it and keeps it checked.
    assert ("target", "tip") in acm.flagged
    assert acm.reason_of("target", "tip") == "Checked"
    found = acm.adversarial_min[k]
    assert -EPS - 1e-4 <= found < 0  # never below the true minimum -EPS
    tip_q, _ = numpy_points(acm.adversarial_q[k])
    np.testing.assert_allclose(found, np.linalg.norm(tip_q - TARGET) - 0.1, atol=2e-5)


def test_never_pairs_and_their_minima(acm):
    # Exact minima by construction (the search may not go below them, and should reach them).
    exact = {
        ("post", "knuckle"): 5.0,
        ("post", "tip"): np.linalg.norm(S - POST) - 2.0 - 0.25,
        ("post", "fore"): np.linalg.norm(S - POST) - 1.85 - 0.25,
        ("hub", "collar"): 0.5 - 0.35,
        ("target", "fore"): (2.1 - EPS) - 1.85 - 0.1,
    }
    for (a, b), dmin in exact.items():
        k = acm.index(a, b)
        assert acm.reason[k] == "Never", (a, b)
        assert acm.min_distance[k] >= dmin - 1e-5, (a, b)
        assert dmin - 1e-4 <= acm.adversarial_min[k] <= dmin + 2e-3, (a, b)
    assert not any(p in acm.flagged for p in exact)


def test_clearance_turns_near_pairs_into_checked(arm):
    # hub-collar stays 0.15 m apart: Never at clearance 0.1, Checked at clearance 0.2. N samples:
    # the sampling program of the ``acm`` fixture (the seed and the clearance are its arguments).
    lo = collision_matrix(arm, n_samples=N, clearance=0.1, adversarial=False)
    hi = collision_matrix(arm, n_samples=N, clearance=0.2, adversarial=False)
    assert lo.reason_of("hub", "collar") == "Never"
    assert hi.reason_of("hub", "collar") == "Checked"
    assert hi.within[hi.index("hub", "collar")] == N


def test_default_clearance_is_largest_threshold_plus_margin(arm):
    from jaxcollide.monitor import pair_thresholds

    full = Robot(arm.kinematics, arm.bodies)
    want = float(np.max(pair_thresholds(full, 0.1))) + 0.05
    assert default_clearance(arm) == pytest.approx(want)
    assert default_clearance(arm, 0.2, 0.0) > default_clearance(arm, 0.1, 0.0) > 0


def test_srdf_round_trip_and_apply(tmp_path, arm, acm):
    path = tmp_path / "synthetic.srdf"
    acm.write_srdf(path)
    back = read_srdf_disabled(path)
    assert back == acm.disabled()
    assert {r for _, _, r in back} <= {"Adjacent", "Default", "Always", "Never"}
    robot = apply_disabled(arm, path)
    assert {frozenset(p) for p in robot.pair_names} == {frozenset(p) for p in acm.checked()}
    assert ("target", "tip") in robot.pair_names  # the flagged pair stays checked
    assert apply_disabled(arm, acm).pair_names == robot.pair_names


def test_bad_input(tmp_path, arm):
    with pytest.raises(ValueError, match="reason must be"):
        write_srdf(tmp_path / "x.srdf", "r", [("a", "b", "Sometimes")])
    with pytest.raises(ValueError, match="expected \\(link1, link2, reason\\)"):
        write_srdf(tmp_path / "x.srdf", "r", [("a", "b")])
    with pytest.raises(ValueError, match="unknown body 'nope'"):
        apply_disabled(arm, [("hub", "nope", "Never")])
    bad = tmp_path / "bad.srdf"
    bad.write_text("<robot><disable_collisions link1='a'")
    with pytest.raises(ValueError, match=r"bad\.srdf"):
        read_srdf_disabled(bad)
    with pytest.raises(ValueError, match="clearance"):
        collision_matrix(arm, n_samples=10, clearance=-1.0)
    with pytest.raises(ValueError, match="always_fraction"):
        collision_matrix(arm, n_samples=10, clearance=0.0, always_fraction=1.5)
    with pytest.raises(ValueError, match="n_samples"):
        collision_matrix(arm, n_samples=0, clearance=0.0)


# ----------------------------------------------------------------------------------------------
# The paper's arm (flat-capped cylinders: the conservative capsule-bounds method)


@pytest.fixture(scope="module")
def paper_acm(paper):
    return collision_matrix(paper, n_samples=4096, seed=1, n_seeds=8, steps=60, chunk=4096)


def test_paper_classes(paper, paper_acm):
    m = paper_acm
    assert m.method == "bounds"  # auto: the arm is made of cylinders
    adjacent = {frozenset(p) for p, why in paper.excluded.items() if why == "adjacent"}
    assert {frozenset(p) for p in m.pair_names if m.reason_of(*p) == "Adjacent"} == adjacent
    ev = np.array([r != "Adjacent" for r in m.reason])
    assert np.all(m.fraction[ev] <= m.fraction_hi[ev])
    # Fig. 10's pair comes within ~0.16 m, inside the default clearance: it must stay checked.
    assert m.clearance > 0.2
    assert m.reason_of("L6", "L8") == "Checked"
    assert m.min_distance[m.index("L6", "L8")] < m.clearance
    for k, r in enumerate(m.reason):
        if r == "Never":  # never within the clearance, by sampling and by the search
            assert m.min_distance[k] >= m.clearance and m.adversarial_min[k] >= m.clearance
    # The model's own exclusions (constant-distance pairs) are classified, not assumed.
    for a, b in [p for p, why in paper.excluded.items() if why == "model"]:
        assert m.reason_of(a, b) in ("Never", "Checked", "Always", "Default")


def test_paper_bounds_sandwich_the_exact_distance(paper):
    """Outer capsules <= exact (reference oracle) <= inner shapes, on the real cylinders."""
    from reference.support import reference_signed_distance

    from jaxcollide.bounds import bound_robots
    from jaxcollide.check import pair_distances
    from jaxcollide.collision_matrix import all_pairs_robot

    full = all_pairs_robot(paper)
    lower, upper = bound_robots(full, "bounds")
    q = np.radians([[89.0, -74, 180, 180, 34, -73, 153], [-97.0, -11, -137, 91, 9, 6, 20]])
    lo = np.asarray(pair_distances(lower, q))
    hi = np.asarray(pair_distances(upper, q))
    shapes = full.world_shapes(q)
    for pair in [("L6", "L8"), ("L0", "L4"), ("L5", "L8")]:
        k = full.pair_names.index(pair)
        ia, ib = (full.body_index(n) for n in pair)
        for c in range(len(q)):
            exact = min(
                reference_signed_distance(
                    jax_tree_index(sa, c), jax_tree_index(sb, c), samples=1500, seeds=3
                )
                for sa in shapes[ia]
                for sb in shapes[ib]
            )
            assert lo[c, k] <= exact + 1e-5 <= hi[c, k] + 2e-5, (pair, c, lo[c, k], exact, hi[c, k])


def jax_tree_index(shape, c):
    import jax

    return jax.tree_util.tree_map(lambda x: np.asarray(x)[c], shape)


def test_paper_never_with_small_clearance(paper):
    # At a 5 cm clearance some pairs are Never; each survived the adversarial search on the exact
    # kernels, which starts at the best sample and so ends no higher than the exact distance there.
    m = collision_matrix(paper, n_samples=4096, seed=1, clearance=0.05, n_seeds=8, steps=60,
                         chunk=4096)  # fmt: skip
    never = [k for k, r in enumerate(m.reason) if r == "Never"]
    assert never
    from jaxcollide.collision_matrix import all_pairs_robot

    full = all_pairs_robot(paper)
    names = [tuple(p) for p in full.pair_names]
    # Padded to 8 rows: the batch shape tests/test_check.py evaluates the all-pairs robot in.
    q_best = m.min_q[never].astype(np.float32)
    rows = -(-len(never) // 8) * 8
    q_best = np.concatenate([q_best, np.repeat(q_best[:1], rows - len(never), axis=0)])
    at_best = np.asarray(jc.self_collision(full, q_best).distances)[: len(never)]
    for j, k in enumerate(never):
        assert m.adversarial_min[k] >= 0.05
        exact_there = at_best[j, names.index(m.pair_names[k])]
        assert m.min_distance[k] <= exact_there + 1e-5  # the sampled figure is a lower bound
        assert m.adversarial_min[k] <= exact_there + 1e-4


# ----------------------------------------------------------------------------------------------
# The default pose, the evidence in the SRDF and the report, one search program per robot


def test_default_configuration_lies_within_the_limits():
    from jaxcollide.collision_matrix import default_configuration

    lim = [(-1.0, 1.0), (0.5, 1.5), (-2.0, -1.0)]
    joints = [
        Joint(f"j{i}", "revolute", f"F{i}", f"F{i + 1}", transform(), [0, 0, 1], lower=a, upper=b,
              velocity=1.0)
        for i, (a, b) in enumerate(lim)
    ]  # fmt: skip
    joints.append(Joint("j3", "continuous", "F3", "F4", transform(), [0, 0, 1], velocity=1.0))
    bodies = [Body("a", "F0", Sphere([0, 0, 0], 0.1)), Body("b", "F4", Sphere([1, 0, 0], 0.1))]
    r = Robot(Kinematics(joints, base="F0"), bodies)
    # 0 where it is within the limits (and for the unlimited joint), else the middle of the range.
    np.testing.assert_array_equal(default_configuration(r), [0.0, 1.0, -1.5, 0.0])
    np.testing.assert_array_equal(
        default_configuration(r, [0.5, 0.6, -1.2, 3.0]), [0.5, 0.6, -1.2, 3.0]
    )
    with pytest.raises(ValueError, match="joint 'j1' = 0 is outside its limits"):
        default_configuration(r, [0.0, 0.0, -1.5, 0.0])
    with pytest.raises(ValueError, match="expected 4 joint values"):
        default_configuration(r, [0.0])


def test_a_default_set_by_the_user(arm):
    m = collision_matrix(arm, n_samples=N, seed=SEED, clearance=0.0, adversarial=False,
                         default=[0.5, 0.0, 0.0])  # fmt: skip
    np.testing.assert_array_equal(m.q_default, [0.5, 0.0, 0.0])
    k = m.index("stop", "upper")  # the arm turned away from the stop: no overlap there
    assert m.default_distance[k] > 0.1 and not m.overlaps_default(k)
    assert m.reason_of("stop", "upper") == "Checked"
    with pytest.raises(ValueError, match="outside its limits"):
        collision_matrix(arm, n_samples=16, clearance=0.0, default=[4.0, 0.0, 0.0])


def _srdf_items(path):
    import xml.etree.ElementTree as ET

    parser = ET.XMLParser(target=ET.TreeBuilder(insert_comments=True))
    return list(ET.parse(path, parser).getroot())


def test_every_disabled_pair_carries_its_evidence(tmp_path, acm):
    import xml.etree.ElementTree as ET

    path = tmp_path / "synthetic.srdf"
    acm.write_srdf(path)
    items = _srdf_items(path)
    assert items[0].tag is ET.Comment and "default pose q = [0.0000" in items[0].text
    pairs = [(k, el) for k, el in enumerate(items) if el.tag == "disable_collisions"]
    assert len(pairs) == len(acm.disabled())
    for k, el in pairs:
        note = items[k - 1]
        assert note.tag is ET.Comment, el.attrib
        assert note.text.strip().startswith(el.get("reason") + ":"), (el.attrib, note.text)
        assert "--" not in note.text
    text = path.read_text()
    assert "Adjacent: joined by joint j2" in text  # e.g. turret-knuckle
    i = acm.index("post", "tip")
    assert acm.evidence(i) in text and "adversarial search (16 starts x 150 steps)" in acm.evidence(
        i
    )
    assert "Always: in collision in 100.00% of 10,000 samples" in acm.evidence(
        acm.index("hub", "knuckle")
    )


def test_report_has_every_pair_and_its_witness(tmp_path, acm):
    import csv

    path = tmp_path / "report.csv"
    acm.write_report(path)
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    assert tuple(rows[0]) == type(acm).REPORT_COLUMNS
    assert [(r["link1"], r["link2"]) for r in rows] == acm.pair_names
    assert [r["class"] for r in rows] == acm.reason
    for r in rows:
        if r["class"] == "Adjacent":
            assert r["collision_rate"] == r["q_smallest"] == ""
    r = rows[acm.index("target", "tip")]
    assert r["flagged"] == "yes" and r["class"] == "Checked"
    q = np.array([float(x) for x in r["q_smallest"].split()])
    tip, _ = numpy_points(q)  # the configuration is where the smallest distance occurred
    np.testing.assert_allclose(float(r["smallest_distance"]), np.linalg.norm(tip - TARGET) - 0.1,
                               atol=2e-5)  # fmt: skip
    q = np.array([float(x) for x in r["q_adversarial"].split()])
    tip, _ = numpy_points(q)
    np.testing.assert_allclose(float(r["adversarial_min"]), np.linalg.norm(tip - TARGET) - 0.1,
                               atol=2e-5)  # fmt: skip
    s = rows[acm.index("stop", "upper")]
    assert s["overlaps_default"] == "yes" and float(s["default_distance_upper"]) < 0
    assert float(s["deepest_certain"]) < 0 and len(s["q_deepest"].split()) == 3


def test_one_search_program_per_robot(arm, acm):
    from jaxcollide.collision_matrix import _adversarial_runner

    run = _adversarial_runner(150, 0.05)
    before = run._cache_size()
    # Another clearance: other candidates (more of them), the same compiled search.
    m = collision_matrix(arm, n_samples=N, seed=SEED, clearance=0.5, n_seeds=16, steps=150)
    assert sum(r == "Never" for r in m.reason) != sum(r == "Never" for r in acm.reason)
    assert run._cache_size() == before == 1


# ----------------------------------------------------------------------------------------------
# Closed-form twins of boxes and cylinders: enclosing shapes below, inscribed ones above


def boxy_arm():
    rng = np.random.default_rng(7)

    def rot():
        Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        return Q * np.sign(np.linalg.det(Q))

    lim = dict(lower=-2.5, upper=2.5, velocity=1.0)
    joints = [
        Joint("j1", "revolute", "B", "F1", transform(), [0, 0, 1], **lim),
        Joint("j2", "revolute", "F1", "F2", transform([0, 0, 0.3]), [0, 1, 0], **lim),
        Joint("j3", "revolute", "F2", "F3", transform([0.4, 0, 0]), [0, 1, 0], **lim),
        Joint("j4", "revolute", "F3", "F4", transform([0.3, 0, 0]), [1, 0, 0], **lim),
    ]
    from jaxcollide.geometry import Box, Cylinder

    bodies = [
        Body("base", "B", [Box([0, 0, 0.05], rot(), [0.15, 0.1, 0.05]),
                           Cylinder([0.25, 0, 0], [0.25, 0, 0.3], 0.06)]),
        Body("pillar", "B", Cylinder([-0.2, 0.1, 0], [-0.2, 0.1, 0.5], 0.05)),
        Body("shoulder", "F1", Box([0, 0, 0.15], rot(), [0.06, 0.05, 0.12])),
        Body("upper", "F2", [Cylinder([0, 0, 0], [0.4, 0, 0], 0.05),
                             Box([0.2, 0.08, 0], rot(), [0.12, 0.03, 0.005])]),
        Body("fore", "F3", [Box([0.15, 0, 0], np.eye(3), [0.15, 0.02, 0.02]),
                            Capsule([0, 0, 0.05], [0.2, 0, 0.05], 0.02)]),
        Body("elbow", "F3", Cylinder([0, -0.06, 0], [0, 0.06, 0], 0.06)),
        Body("hand", "F4", [Box([0.05, 0, 0], rot(), [0.03, 0.03, 0.03]),
                            Sphere([0.1, 0, 0], 0.04), Cylinder([0.1, 0, 0], [0.14, 0, 0], 0.05)]),
    ]  # fmt: skip
    return Robot(Kinematics(joints, base="B"), bodies, name="boxy")


def test_box_and_cylinder_twins_bound_the_exact_distances():
    import jax

    from jaxcollide.bounds import enclosing_box_shape, inscribed_box_shape
    from jaxcollide.check import pair_distances
    from jaxcollide.collision_matrix import all_pairs_robot, pair_bounds, sampled_distances

    full = all_pairs_robot(boxy_arm())
    comb, spec = sampled_distances(full, "auto")
    assert spec.value[0] == "bounds"
    # No box kernel is evaluated: the boxes' pairs go through their twins.
    kinds = {(g.kind_a, g.kind_b) for g in comb.groups}
    assert ("cylinder", "cylinder") in kinds and not any("box" in k for k in kinds)
    q = np.asarray(sampler(full, 5)(np.arange(256, dtype=np.int32)), np.float32)
    lo, up = (np.asarray(x) for x in jax.jit(pair_bounds)(comb, spec, q))
    exact = np.asarray(pair_distances(full, q))
    tol = 2e-5  # float32 round-off of the kernels
    assert np.all(lo <= exact + tol), np.max(lo - exact)
    assert np.all(exact <= up + tol), np.max(exact - up)
    # Not vacuous: both sides collide somewhere, and the bounds are close where boxes meet.
    assert (up < 0).any() and (lo < 0).any() and ((lo > 0) & (exact > 0)).mean() > 0.5
    # Each twin of a box, alone: inside or around it (every corner inside the enclosing shape;
    # the inscribed one within the box's faces).
    for b in full.bodies:
        for s in b.shapes:
            if s.kind != "box":
                continue
            c, R, e = (
                np.asarray(getattr(s, f), np.float64)
                for f in ("center", "rotation", "half_extents")
            )
            corners = c + (np.array(np.meshgrid(*[[-1, 1]] * 3)).reshape(3, -1).T * e) @ R.T
            out, inn = enclosing_box_shape(s), inscribed_box_shape(s)
            # (1e-7: the shapes were built in float32, so their rotations are orthonormal to ~1e-8)
            assert np.all(_point_distance(out, corners) <= 1e-7)
            for p in _surface_points(inn):
                local = (p - c) @ R
                assert np.all(np.abs(local) <= e + 1e-7)


def _point_distance(shape, pts):
    """Signed distance of points to a sphere or capsule (float64 NumPy)."""
    if shape.kind == "sphere":
        return np.linalg.norm(pts - np.asarray(shape.center), axis=-1) - float(shape.radius)
    p0, p1 = np.asarray(shape.p0), np.asarray(shape.p1)
    u = p1 - p0
    t = np.clip((pts - p0) @ u / (u @ u), 0.0, 1.0)
    return np.linalg.norm(pts - (p0 + t[:, None] * u), axis=-1) - float(shape.radius)


def _surface_points(shape, n=200):
    """Points on the surface of a sphere or capsule (its farthest reach in every direction)."""
    rng = np.random.default_rng(0)
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    if shape.kind == "sphere":
        return np.asarray(shape.center) + float(shape.radius) * d
    ends = [np.asarray(shape.p0), np.asarray(shape.p1)]
    return np.concatenate([e + float(shape.radius) * d for e in ends])


# ----------------------------------------------------------------------------------------------
# Auditing another SRDF, and the command line


def test_audit_lists_the_disabled_pairs_that_collide(acm):
    from jaxcollide.audit import audit_srdf

    shipped = [("knuckle", "hub", "Default"), ("target", "tip", "Never"), ("post", "tip", "Never"),
               ("stop", "upper", "Default"), ("turret", "knuckle", "Adjacent"),
               ("hub", "nope", "Never")]  # fmt: skip
    a = audit_srdf(acm, shipped, name="shipped.srdf")
    got = {(e.link1, e.link2): e for e in a.entries}
    assert [(e.link1, e.link2) for e in a.entries] == [p[:2] for p in shipped]
    assert got["knuckle", "hub"].verdict == "collides" and got["knuckle", "hub"].rate == 1.0
    # Found by the search only (sampling missed it): a collision, with the search's witness.
    tt = got["target", "tip"]
    assert tt.verdict == "collides" and tt.rate == 0.0 and tt.depth < 0
    tip, _ = numpy_points(tt.witness)
    assert np.linalg.norm(tip - TARGET) - 0.1 < 0
    su = got["stop", "upper"]
    assert su.verdict == "collides" and su.depth < 0 and su.witness is not None
    assert got["post", "tip"].verdict == "no collision found"
    assert got["turret", "knuckle"].verdict == "adjacent"
    assert got["hub", "nope"].verdict == "unknown link"
    assert {(e.link1, e.link2) for e in a.colliding()} == {("knuckle", "hub"), ("target", "tip"),
                                                          ("stop", "upper")}  # fmt: skip
    text = a.summary()
    assert "audit of shipped.srdf: 6 disabled pairs; 3 collide" in text
    assert "meshes: not checked" in text and "target-tip (Never; ours: Checked): collides" in text


def test_cli_acm_report_default_pose_and_audit(tmp_path, capsys, arm):
    from jaxcollide.cli import main
    from jaxcollide.model_file import save_robot

    model = tmp_path / "arm.toml"
    save_robot(arm, model)
    shipped = tmp_path / "shipped.srdf"
    write_srdf(shipped, "synthetic", [("hub", "knuckle", "Default"), ("post", "tip", "Never")])
    out, report = tmp_path / "out.srdf", tmp_path / "pairs.csv"
    rc = main(["acm", "--robot", str(model), "--samples", str(N), "--seed", str(SEED),
               "--clearance", "0", "--no-adversarial", "--quiet", "--default-deg", "-10,20,30",
               "--out", str(out), "--report", str(report), "--audit", str(shipped)])  # fmt: skip
    text = capsys.readouterr().out
    assert rc == 0
    assert f"wrote {out}" in text and f"wrote {report}" in text
    assert (
        "audit of " + str(shipped) in text
        and "hub-knuckle (Default; ours: Always): collides" in text
    )
    assert "meshes: not checked (the robot is not a URDF)" in text
    assert "<!-- Always: in collision in 100.00%" in out.read_text()
    assert "default pose q = [-0.1745, 0.3491, 0.5236]" in out.read_text()
    assert len(report.read_text().splitlines()) == 1 + 55
    # acm takes --srdf like every subcommand, and audits it (it classifies every pair itself).
    rc = main(["acm", "--robot", str(model), "--samples", "64", "--clearance", "0",
               "--no-adversarial", "--quiet", "--srdf", str(shipped)])  # fmt: skip
    assert rc == 0 and "audit of " + str(shipped) in capsys.readouterr().out
    rc = main(["acm", "--robot", str(model), "--samples", "64", "--default-deg", "200,0,0"])
    err = capsys.readouterr().err
    assert rc == 2 and "--default-deg: joint 'j1' = 200 deg is outside its limits" in err
