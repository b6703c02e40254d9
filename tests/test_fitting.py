"""Mesh fits: exact minimal circles, enclosing cylinders/capsules that contain every vertex,
volumes against the convex hull and against trimesh's independent minimum_cylinder."""

from __future__ import annotations

import itertools
import sysconfig
from pathlib import Path

import numpy as np
import pytest
import trimesh

from jaxcollide import fitting

# example-robot-data installs its files under the running interpreter's site-packages.
ROBOTS = Path(sysconfig.get_paths()["purelib"]) / "cmeel.prefix/share/example-robot-data/robots"
MESHES = [
    "panda_description/meshes/collision/link1.stl",
    "panda_description/meshes/collision/hand.stl",
    "ur_description/meshes/ur5/collision/forearm.stl",
    "kinova_description/meshes/arm.dae",
]


def _brute_force_circle(P):
    """Smallest circle among all pair- and triple-defined circles that contains every point."""
    best = np.inf
    for i, j in itertools.combinations(range(len(P)), 2):
        c = 0.5 * (P[i] + P[j])
        r = np.linalg.norm(P - c, axis=1).max()
        best = min(best, r)
    for i, j, k in itertools.combinations(range(len(P)), 3):
        A = 2 * np.array([P[j] - P[i], P[k] - P[i]])
        if abs(np.linalg.det(A)) < 1e-12:
            continue
        b = np.array([P[j] @ P[j] - P[i] @ P[i], P[k] @ P[k] - P[i] @ P[i]])
        c = np.linalg.solve(A, b)
        best = min(best, np.linalg.norm(P - c, axis=1).max())
    return best


@pytest.mark.parametrize("n", [1, 2, 3, 9, 14])
def test_min_enclosing_circle_matches_brute_force(n):
    rng = np.random.default_rng(n)
    for _ in range(5):
        P = rng.normal(size=(n, 2)) * rng.uniform(0.01, 3.0)
        c, r = fitting.min_enclosing_circle(P)
        assert np.all(np.linalg.norm(P - c, axis=1) <= r * (1 + 1e-12))
        ref = 0.0 if n == 1 else _brute_force_circle(P)
        assert r == pytest.approx(ref, rel=1e-9, abs=1e-15)


def test_min_enclosing_circle_many_points_and_degenerate():
    rng = np.random.default_rng(0)
    # Points on a known circle plus interior points: the answer is that circle (filter path, N > 32).
    ang = rng.uniform(0, 2 * np.pi, 400)
    P = np.stack([1.0 + 2.0 * np.cos(ang), -3.0 + 2.0 * np.sin(ang)], 1)
    inner = rng.uniform(-0.5, 0.5, (500, 2)) + np.array([1.0, -3.0])
    P = np.concatenate([P, inner])
    c, r = fitting.min_enclosing_circle(P)
    assert r == pytest.approx(2.0, rel=1e-6)
    np.testing.assert_allclose(c, [1.0, -3.0], atol=1e-5)
    # Collinear and repeated points.
    L = np.stack([np.linspace(0, 4, 50), 2 * np.linspace(0, 4, 50)], 1)
    c, r = fitting.min_enclosing_circle(np.concatenate([L, L]))
    assert r == pytest.approx(np.hypot(2, 4), rel=1e-12)
    with pytest.raises(ValueError, match="shape"):
        fitting.min_enclosing_circle(np.zeros((0, 2)))
    with pytest.raises(ValueError, match="NaN"):
        fitting.min_enclosing_circle([[0.0, np.nan]])


def _random_rotation(rng):
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return q * np.sign(np.linalg.det(q))


def test_fit_cylinder_recovers_a_known_cylinder():
    # Points on the surface of a cylinder (r 0.07, length 0.4) in a random pose: the minimal
    # enclosing cylinder is that cylinder (hand-checkable answer).
    rng = np.random.default_rng(3)
    R = _random_rotation(rng)
    t = np.array([0.3, -0.1, 0.5])
    ang = rng.uniform(0, 2 * np.pi, 600)
    z = rng.uniform(-0.2, 0.2, 600)
    local = np.stack([0.07 * np.cos(ang), 0.07 * np.sin(ang), z], 1)
    local[:20, 2] = -0.2
    local[20:40, 2] = 0.2
    P = local @ R.T + t
    fit = fitting.fit_cylinder(P)
    assert fit.radius == pytest.approx(0.07, rel=2e-3)
    assert np.linalg.norm(fit.p1 - fit.p0) == pytest.approx(0.4, rel=2e-3)
    assert abs(fit.axis @ R[:, 2]) == pytest.approx(1.0, abs=1e-5)
    assert fitting.contains(fit, P, tol=1e-12).all()  # float64 round-off of the test itself
    # A margin grows the radius and both ends.
    grown = fitting.fit_cylinder(P, margin=0.01)
    assert grown.radius == pytest.approx(fit.radius + 0.01, abs=1e-4)
    assert np.linalg.norm(grown.p1 - grown.p0) == pytest.approx(0.42, rel=2e-3)


def test_fit_rejects_bad_input():
    with pytest.raises(ValueError, match="margin"):
        fitting.fit_cylinder(np.eye(3), margin=-1.0)
    with pytest.raises(ValueError, match=r"shape \(N >= 1, 3\)"):
        fitting.fit_cylinder(np.zeros((4, 2)))
    with pytest.raises(ValueError, match="NaN"):
        fitting.fit_capsule([[0.0, 0.0, np.inf]])
    with pytest.raises(ValueError, match="unknown kind"):
        fitting.fit_mesh(np.eye(3), kind="cone")
    with pytest.raises(ValueError, match="segments"):
        fitting.fit_cylinders(np.eye(3), segments=0)


@pytest.fixture(scope="module")
def meshes():
    out = {}
    for name in MESHES:
        m = trimesh.load(ROBOTS / name, force="mesh")
        out[name] = np.asarray(m.vertices, dtype=np.float64)
    return out


@pytest.fixture(scope="module")
def mesh_fits(meshes):
    return {
        name: {
            kind: fitting.fit_mesh(V, kind=kind, margin=0.0, segments=3)
            for kind in ("cylinder", "capsule", "cylinders", "pyroki_capsule")
        }
        for name, V in meshes.items()
    }


@pytest.mark.parametrize("name", MESHES)
def test_mesh_fits_contain_every_vertex(meshes, mesh_fits, name):
    V = meshes[name]
    for kind, mf in mesh_fits[name].items():
        capsule = kind in ("capsule", "pyroki_capsule")
        inside = np.zeros(len(V), dtype=bool)
        for s in mf.shapes:
            f = fitting.CylinderAxisFit(
                np.asarray(s.p0, np.float64), np.asarray(s.p1, np.float64), float(s.radius), 0.0
            )
            # float32 storage of the shape fields rounds by ~1e-7 relative.
            inside |= fitting.contains(f, V, capsule=capsule, tol=1e-6)
        assert inside.all(), (name, kind, int((~inside).sum()))
        assert mf.ratio >= 1.0
        print(
            f"{name} {kind}: volume {mf.volume:.4e} m^3, hull {mf.hull_volume:.4e}, x{mf.ratio:.2f}"
        )


@pytest.mark.parametrize("name", MESHES)
def test_cylinder_fit_no_worse_than_trimesh(meshes, mesh_fits, name):
    # trimesh.bounds.minimum_cylinder is an independent implementation of the same objective.
    res = trimesh.bounds.minimum_cylinder(trimesh.convex.convex_hull(meshes[name]))
    ref = np.pi * res["radius"] ** 2 * res["height"]
    fits = mesh_fits[name]
    assert fits["cylinder"].volume <= ref * 1.001
    # Several pieces along the axis never need more volume than one cylinder.
    assert fits["cylinders"].volume <= fits["cylinder"].volume * (1 + 1e-9)
    # pyroki's capsule spans the whole cylinder height plus two caps: never smaller than ours.
    assert fits["capsule"].volume <= fits["pyroki_capsule"].volume * (1 + 1e-9)


def test_stepped_cylinders_beat_one_cylinder_on_a_tapered_link():
    # A cone-like link (radius 0.1 at one end, 0.02 at the other): 4 slabs need clearly less volume.
    rng = np.random.default_rng(1)
    z = rng.uniform(0, 1, 2000)
    ang = rng.uniform(0, 2 * np.pi, 2000)
    r = 0.1 - 0.08 * z
    P = np.stack([r * np.cos(ang), r * np.sin(ang), z], 1)
    one = fitting.fit_mesh(P, "cylinder").volume
    four = fitting.fit_mesh(P, "cylinders", segments=4)
    assert four.volume < 0.75 * one
    assert len(four.shapes) == 4
    f = [
        fitting.CylinderAxisFit(np.asarray(s.p0), np.asarray(s.p1), float(s.radius), 0)
        for s in four.shapes
    ]
    assert np.all(np.any([fitting.contains(x, P, tol=1e-6) for x in f], axis=0))


def _fit_values(mf):
    return [(s.p0, s.p1, s.radius) for s in mf.shapes], mf.volume, mf.hull_volume


def _same_fit(a, b):
    (sa, va, ha), (sb, vb, hb) = _fit_values(a), _fit_values(b)
    return (
        a.kind == b.kind
        and len(sa) == len(sb)
        and all(
            np.array_equal(np.asarray(x), np.asarray(y))
            for s, t in zip(sa, sb, strict=True)
            for x, y in zip(s, t, strict=True)
        )
        and va == vb
        and ha == hb
    )


def test_fit_mesh_cache_gives_the_same_fit(tmp_path, monkeypatch):
    """A fit is kept in the process and on disk, keyed on the points and the arguments: a second
    process (here: an empty in-process memo) reads the same values without fitting; another margin
    or another point set fits anew; an unreadable file is ignored; JAXCOLLIDE_NO_CACHE keeps
    nothing on disk."""
    monkeypatch.delenv("JAXCOLLIDE_NO_CACHE", raising=False)
    monkeypatch.setenv("JAXCOLLIDE_CACHE_DIR", str(tmp_path / "xla"))
    monkeypatch.setattr(fitting, "_FIT_MEMO", {})
    d = fitting.fit_cache_dir()
    assert d == tmp_path / "xla-fits"
    P = np.random.default_rng(4).normal(size=(200, 3)) * [0.05, 0.05, 0.3]
    first = fitting.fit_mesh(P, "cylinders", margin=0.01, segments=2)
    files = sorted(d.glob("*.npz"))
    assert len(files) == 1

    calls = []
    real = fitting.fit_cylinders

    def counting(*a, **k):
        calls.append(1)
        return real(*a, **k)

    monkeypatch.setattr(fitting, "fit_cylinders", counting)
    fitting._FIT_MEMO.clear()
    again = fitting.fit_mesh(P, "cylinders", margin=0.01, segments=2)
    assert calls == [] and _same_fit(first, again)
    assert not np.shares_memory(first.shapes[0].p0, again.shapes[0].p0)  # copies, not views
    assert fitting.fit_mesh(P.copy(), "cylinders", margin=0.01, segments=2) is not None
    assert calls == []  # the same points in another array: the same key
    fitting.fit_mesh(P, "cylinders", margin=0.02, segments=2)
    fitting.fit_mesh(P + np.array([0.0, 0.0, 1e-9]), "cylinders", margin=0.01, segments=2)
    assert len(calls) == 2 and len(list(d.glob("*.npz"))) == 3

    files[0].write_bytes(b"not a fit")  # unreadable: fitted again, the same values
    fitting._FIT_MEMO.clear()
    redone = fitting.fit_mesh(P, "cylinders", margin=0.01, segments=2)
    assert len(calls) == 3 and _same_fit(first, redone)
    assert not list(d.glob("*.tmp"))

    monkeypatch.setenv("JAXCOLLIDE_NO_CACHE", "1")
    assert fitting.fit_cache_dir() is None
    fitting._FIT_MEMO.clear()
    fitting.fit_mesh(P, "capsule")
    assert len(list(d.glob("*.npz"))) == 3  # nothing written
