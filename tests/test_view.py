"""The browser viewer (jaxcollide.viewer, ``jaxcollide view``), tested in a real browser.

One headless Chromium (Debian's ``chromium``; ``make test`` installs it where it can) and one viewer
serve every browser test of this file. Without a browser those tests fail, saying how to install
one. The robot is small and made of every shape kind (a cylinder column and a box pedestal, not
checked; capsule links, a sphere tool and a sphere obstacle in the world, checked), so that its
closed-form pairs compile in seconds; the paper arm goes through the same code.
"""

from __future__ import annotations

import io
import math
import re
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

import jaxcollide as jc
from jaxcollide.cli import main
from jaxcollide.viewer import Evaluator, load_trajectory, shape_mesh
from jaxcollide.viewer.browser import (
    CANVAS_ONLY,
    CANVAS_ONLY_OFF,
    CANVAS_READY,
    Browser,
    find_chromium,
)
from jaxcollide.viewer.browser import wait_until_stable as stable_png
from jaxcollide.viewer.evaluate import RED, UNCHECKED, clearance_color
from jaxcollide.viewer.slice_map import make_slice_map
from jaxcollide.viewer.trajectory import Trajectory

Q0 = [0.3, 0.5, -1.0, 1.2]  # the tool 0.26 m from the ball: free, above every threshold
Q_NEAR = [0.0, -0.35, -0.9, 1.0]  # the forearm in the ball: in collision, the monitor aborts
WIDTH, HEIGHT = 1000, 700


def tiny_robot() -> jc.Robot:
    kin = jc.from_dh(
        [(0.4, 0.0, math.pi / 2), (0.0, 0.5, 0.0), (0.0, 0.4, 0.0), (0.0, 0.3, 0.0)],
        lower=[-3.0, -2.0, -2.5, -2.5],
        upper=[3.0, 2.0, 2.5, 2.5],
        velocity=[0.5, 0.5, 0.8, 0.8],
    )
    bodies = [
        jc.Body("column", "O0", jc.Cylinder([0, 0, -0.4], [0, 0, 0], 0.08)),
        jc.Body("pedestal", "O0", jc.Box([0, 0, -0.45], None, [0.2, 0.2, 0.05])),
        jc.Body("upper", "O2", jc.Capsule([-0.5, 0, 0], [0, 0, 0], 0.05)),
        jc.Body("fore", "O3", jc.Capsule([-0.4, 0, 0], [-0.05, 0, 0], 0.04)),
        jc.Body("hand", "O4", jc.Capsule([-0.3, 0, 0], [-0.05, 0, 0], 0.04)),
        jc.Body("tool", "O4", jc.Sphere([0, 0, 0], 0.06)),
        jc.Body("ball", "world", jc.Sphere([0.6, 0, 0.1], 0.15)),
    ]
    movers = [b.name for b in bodies[2:]]
    exclude = [(base, m) for base in ("column", "pedestal") for m in movers]
    return jc.Robot(kin, bodies, exclude=exclude, name="tiny")


@pytest.fixture(scope="module")
def tiny():
    return tiny_robot()


@pytest.fixture(scope="module")
def evaluator(tiny):
    return Evaluator(tiny, 0.1)


@pytest.fixture(scope="module")
def traj_file(tmp_path_factory, tiny):
    """A trajectory as ``jaxcollide plan`` writes it."""
    path = tmp_path_factory.mktemp("view") / "traj.npz"
    q = np.array([Q0, [0.1, 0.2, -1.0, 1.1], Q_NEAR])
    np.savez(path, q=q, t=np.array([0.0, 1.0, 2.0]), clearance=np.float64(0.01),
             success=np.bool_(True), margin=np.float64(0.05))  # fmt: skip
    return path


@pytest.fixture(scope="module")
def viewer(tiny, evaluator, traj_file):
    from jaxcollide.viewer.server import Viewer

    v = Viewer(tiny, Q0, trajectory=load_trajectory(traj_file, tiny.dof), port=0,
               map_joints=(1, 2), map_res=16, evaluator=evaluator, environment_map=False)  # fmt: skip
    yield v
    v.close()


@pytest.fixture(scope="module")
def browser():
    exe = find_chromium()
    if exe is None:
        pytest.fail(
            "no Chromium for the viewer's browser tests: `make test` installs Debian's chromium "
            "when run as root; else apt-get install chromium or set JAXCOLLIDE_CHROMIUM",
            pytrace=False,
        )
    with Browser(exe, WIDTH, HEIGHT) as b:
        yield b


def camera_query(viewer) -> str:
    """URL parameters that fix the camera (the live page and an export then match)."""
    pos, look = viewer.camera
    fmt = ",".join
    return (f"?initialCameraPosition={fmt(f'{c:.4f}' for c in pos)}"
            f"&initialCameraLookAt={fmt(f'{c:.4f}' for c in look)}")  # fmt: skip


READOUT_JS = (
    "(() => { const p = [...document.querySelectorAll('p')]"
    ".find(e => e.textContent.startsWith('min distance')); return p ? p.textContent : ''; })()"
)


@pytest.fixture(scope="module")
def page(browser, viewer):
    """The live page, loaded once with a fixed camera."""
    browser.goto(viewer.url + camera_query(viewer))
    browser.wait_for(CANVAS_READY)
    browser.wait_for(READOUT_JS)
    assert viewer.wait_for_map()
    return browser


def rgb(png: bytes) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(np.int16)


def changed(a: np.ndarray, b: np.ndarray, tol: int = 30) -> int:
    """Pixels whose colour differs by more than ``tol`` (sum over channels)."""
    return int((np.abs(a - b).sum(axis=-1) > tol).sum())


def scene_shot(b: Browser) -> np.ndarray:
    """The 3-D canvas alone (panel, labels and notifications hidden), once it stopped changing."""
    b.evaluate(CANVAS_ONLY)
    try:
        return rgb(stable_png(b))
    finally:
        b.evaluate(CANVAS_ONLY_OFF)


def readout_numbers(text: str) -> dict:
    m = re.search(r"min distance (-?[\d.]+) m \((\w+)–(\w+)\)", text)
    k = re.search(r"deciding pair (\w+)–(\w+): distance (-?[\d.]+) m, threshold (-?[\d.]+) m", text)
    a = re.search(r"abort: (YES|no)", text)
    assert m and k and a, text
    return {
        "min": float(m.group(1)),
        "closest": (m.group(2), m.group(3)),
        "pair": (k.group(1), k.group(2)),
        "distance": float(k.group(3)),
        "threshold": float(k.group(4)),
        "abort": a.group(1) == "YES",
    }


def assert_readout_is_the_librarys(text: str, robot, q) -> None:
    """The read-out says what self_collision and Monitor.step say at ``q``."""
    got = readout_numbers(text)
    r = jc.self_collision(robot, np.asarray(q))
    d = np.asarray(r.distances, np.float64)
    thr = jc.Monitor(robot, 0.1).thresholds
    k = int(np.argmin(d - thr))
    assert got["min"] == pytest.approx(float(r.min_distance), abs=6e-5)
    assert got["closest"] == r.closest_names()
    assert got["pair"] == robot.pair_names[k]
    assert got["distance"] == pytest.approx(d[k], abs=6e-5)
    assert got["threshold"] == pytest.approx(thr[k], abs=6e-5)
    assert got["abort"] == jc.Monitor(robot, 0.1).step(np.asarray(q)).abort


# ----------------------------------------------------------------------------------------------
# In the browser


def test_screenshot_shows_the_robot(page, viewer):
    viewer.set_q(Q0)
    with_robot = scene_shot(page)
    background = np.array([255, 255, 255])
    assert changed(with_robot, background[None, None]) > 0.02 * WIDTH * HEIGHT  # not blank
    handle = viewer.server.scene.get_handle_by_name("/robot")
    handle.visible = False
    try:
        without = scene_shot(page)
    finally:
        handle.visible = True
    assert changed(with_robot, without) > 3000  # the robot's own pixels
    # The bodies are drawn in their clearance colours: the free ones neutral, the pedestal grey.
    blueish = (with_robot[..., 2] - with_robot[..., 0] > 25).sum()
    assert blueish > 1000


def test_two_configurations_render_differently(page, viewer):
    viewer.set_q(Q0)
    a = scene_shot(page)
    viewer.set_q(Q_NEAR)
    b = scene_shot(page)
    assert changed(a, b) > 3000
    # Below its threshold the hand turns red.
    red = ((b[..., 0] > 180) & (b[..., 1] < 80) & (b[..., 2] < 80)).sum()
    assert red > 200 and red > ((a[..., 0] > 180) & (a[..., 1] < 80) & (a[..., 2] < 80)).sum()


def test_moving_a_slider_updates_the_readout(page, viewer, tiny):
    viewer.set_q(Q0)
    page.wait_for(f"{READOUT_JS}.includes('{viewer.snapshot.min_distance:.4f}')")
    before = page.evaluate(READOUT_JS)
    assert_readout_is_the_librarys(before, tiny, Q0)
    # Click on joint 3's slider track at 20 % of its length, as a user would.
    box = page.evaluate(
        "(() => { const r = document.querySelectorAll('[role=slider]')[2]"
        ".closest('.mantine-Slider-root').getBoundingClientRect();"
        " return [r.left, r.top, r.width, r.height]; })()"
    )
    page.click(box[0] + 0.2 * box[2], box[1] + 0.5 * box[3])
    page.wait_for(f"{READOUT_JS} !== {before!r}".replace("\n", "\\n"), timeout=15)
    shown = float(page.evaluate("document.querySelectorAll('[role=slider]')[2]"
                                ".getAttribute('aria-valuenow')"))  # fmt: skip
    lo, hi = math.degrees(tiny.q_lower[2]), math.degrees(tiny.q_upper[2])
    assert lo < shown < lo + 0.4 * (hi - lo)  # near where the click was
    q = viewer.q
    assert q[2] == pytest.approx(math.radians(shown), abs=1e-9)
    assert np.allclose(q[[0, 1, 3]], np.asarray(Q0)[[0, 1, 3]])  # the other joints kept
    time.sleep(0.3)  # the last update has reached the page
    assert_readout_is_the_librarys(page.evaluate(READOUT_JS), tiny, q)


def project(camera, p, width, height):
    """Page coordinates of world point ``p`` seen by a viser camera (vertical fov, radians)."""
    pos, look = np.asarray(camera.position), np.asarray(camera.look_at)
    f = (look - pos) / np.linalg.norm(look - pos)
    r = np.cross(f, np.asarray(camera.up_direction))
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    v = np.asarray(p) - pos
    t = math.tan(camera.fov / 2)
    x, y = (v @ r) / ((v @ f) * t * camera.aspect), (v @ u) / ((v @ f) * t)
    return (x + 1) / 2 * width, (1 - y) / 2 * height


def test_clicking_the_map_sets_its_two_joints(page, viewer):
    viewer.set_q(Q0)
    camera = next(iter(viewer.server.get_clients().values())).camera
    target_u, target_v = 0.25, 0.7
    point = (viewer._map_centre + (target_u - 0.5) * viewer._map_w * viewer._right
             + (target_v - 0.5) * viewer._map_w * np.array([0.0, 0.0, 1.0]))  # fmt: skip
    x, y = project(camera, point, WIDTH, HEIGHT)
    page.click(x, y)
    end = time.monotonic() + 10
    while np.allclose(viewer.q, Q0) and time.monotonic() < end:
        time.sleep(0.05)
    sl = viewer._map.slice
    qa, qb = viewer.q[1], viewer.q[2]
    cell_a = (sl.axis0[-1] - sl.axis0[0]) / 40  # within a few pixels of the point clicked
    cell_b = (sl.axis1[-1] - sl.axis1[0]) / 40
    assert qa == pytest.approx(sl.axis0[0] + target_u * (sl.axis0[-1] - sl.axis0[0]), abs=cell_a)
    assert qb == pytest.approx(sl.axis1[0] + target_v * (sl.axis1[-1] - sl.axis1[0]), abs=cell_b)
    assert viewer.q[0] == Q0[0] and viewer.q[3] == Q0[3]


def test_trajectory_plays_and_pauses_from_the_page(page, viewer, tiny):
    viewer.set_q(Q0)
    viewer._time.value = 0.0
    times, dmin, _ = viewer.trajectory_clearance  # the clearance plotted along it
    qs = np.stack([viewer.trajectory.at(t) for t in times])
    assert np.allclose(dmin, np.asarray(jc.min_distance(tiny, qs)), atol=1e-6)
    button = "[...document.querySelectorAll('button')].find(b => b.innerText.trim() === '{}')"
    box = page.evaluate(f"(() => {{ const r = {button.format('Play')}.getBoundingClientRect();"
                        " return [r.left + r.width / 2, r.top + r.height / 2]; })()")  # fmt: skip
    page.click(*box)
    page.wait_for(f"!!{button.format('Pause')}", timeout=10)
    time.sleep(0.6)
    page.click(*box)
    page.wait_for(f"!!{button.format('Play')}", timeout=10)
    t = float(viewer._time.value)
    assert 0.2 < t < viewer.trajectory.duration
    time.sleep(0.3)
    assert float(viewer._time.value) == t  # paused
    assert np.allclose(viewer.q, viewer.trajectory.at(t))
    assert_readout_is_the_librarys(page.evaluate(READOUT_JS), tiny, viewer.q)


def test_exported_page_renders_the_same_scene(page, viewer, tiny, tmp_path):
    """`jaxcollide view --export` writes a page that opens from a file and shows the scene the
    live page shows (same robot, configuration, map and camera)."""
    # The same first configuration as the live viewer's, so that the layout (map, camera) is too.
    q_deg = ",".join(f"{math.degrees(v):.9f}" for v in Q0)
    model = tmp_path / "tiny.toml"
    jc.save_robot(tiny, model)
    out = tmp_path / "scene.html"
    rc = main(["view", "--robot", str(model), "--deg", q_deg, "--map-joints", "2,3",
               "--map-res", "16", "--plain-lighting", "--export", str(out)])  # fmt: skip
    assert rc == 0 and out.stat().st_size > 100_000
    viewer.set_q(np.radians([float(v) for v in q_deg.split(",")]))
    assert viewer.wait_for_map()
    background = np.array([255, 255, 255])[None, None]
    for _ in range(3):  # a loaded machine may still be streaming the scene to a page
        # A fresh page: the clicks of the other tests may have nudged the camera.
        page.goto(viewer.url + camera_query(viewer))
        page.wait_for(READOUT_JS)
        live = scene_shot(page)
        page.goto(out.as_uri() + camera_query(viewer))
        try:
            page.wait_for(CANVAS_READY)
            exported = scene_shot(page)
            # No server: the page needs none.
            assert page.evaluate("location.protocol") == "file:"
        finally:
            page.goto(viewer.url + camera_query(viewer))
            page.wait_for(READOUT_JS)
        drawn = changed(live, background)
        differ = np.argwhere(np.abs(live - exported).sum(axis=-1) > 30)
        if drawn > 0.02 * WIDTH * HEIGHT and len(differ) < 0.005 * drawn:
            break
    assert drawn > 0.02 * WIDTH * HEIGHT
    # The same picture (here: pixel for pixel); else say where they differ.
    where = (differ.min(axis=0), differ.max(axis=0)) if len(differ) else ()
    assert len(differ) < 0.005 * drawn, f"{len(differ)} of {drawn} pixels differ, rows/cols {where}"
    # And the export of a trajectory is an animation: it holds more than one frame of the scene.
    anim = tmp_path / "traj.html"
    viewer.export_html(anim)
    assert anim.stat().st_size > out.stat().st_size


# ----------------------------------------------------------------------------------------------
# Without a browser


def test_evaluator_matches_the_library(evaluator, tiny):
    s = evaluator.at(Q_NEAR)
    r = jc.self_collision(tiny, np.asarray(Q_NEAR))
    assert np.allclose(s.distances, np.asarray(r.distances))
    assert s.closest_pair == r.closest_names()
    d = jc.Monitor(tiny, 0.1).step(np.asarray(Q_NEAR))
    assert s.decision.abort == d.abort and d.abort
    pa, pb = s.witness
    assert np.linalg.norm(pb - pa) == pytest.approx(abs(s.min_distance), abs=1e-5)
    hand = tiny.body_index("hand")
    assert tuple(s.colors[hand]) == RED and tuple(s.colors[0]) == UNCHECKED
    with pytest.raises(ValueError, match="4 joints"):
        evaluator.at([0.0, 0.0])


def test_clearance_colors():
    assert clearance_color(-0.1) == RED and clearance_color(float("nan")) == RED
    assert clearance_color(float("inf")) == UNCHECKED
    near, far = clearance_color(0.01), clearance_color(10.0)
    assert near[0] > far[0] and near != far


@pytest.mark.parametrize(
    "shape",
    [
        jc.Cylinder([0, 0, 0], [0, 0, 1.0], 0.2),
        jc.Capsule([0, 0, 0], [1.0, 0, 0], 0.1),
        jc.Sphere([1.0, 2.0, 3.0], 0.5),
        jc.Box([0, 0, 0], None, [0.1, 0.2, 0.3]),
    ],
    ids=lambda s: s.kind,
)
def test_shape_meshes_lie_on_the_shape(shape):
    m = shape_mesh(shape)
    assert m.faces.max() < len(m.vertices) and len(m.faces) > 10
    # No vertex lies outside the shape, and (but for a capsule's hidden inner halves of its end
    # balls) every one is on its surface: a tiny sphere there touches it.
    pts = np.asarray(m.vertices, np.float64)
    d = np.asarray(jc.signed_distance(jc.Sphere(pts, 1e-9), shape))
    on = np.abs(d) < 1e-4
    assert np.all(d < 1e-4) and on.mean() > (0.7 if shape.kind == "capsule" else 0.999)


def test_slice_map_orientation_and_coordinates(tiny, evaluator):
    m = make_slice_map(tiny, (1, 2), Q0, 8, evaluator.thresholds)
    assert m.image.shape == (8, 8, 3)
    # Row 0 is joint b's upper end, column 0 joint a's lower end.
    from jaxcollide.viewer.slice_map import slice_colors

    colors = slice_colors(m.slice)
    assert np.array_equal(m.image[-1, 0], colors[0, 0])
    assert np.array_equal(m.image[0, -1], colors[-1, -1])
    qa, qb = m.joints_at(0.25, 0.75)
    assert m.position_of(qa, qb) == pytest.approx((0.25, 0.75))


def test_urdf_meshes_and_the_viewer_beside_the_bodies(tiny, evaluator):
    import os
    import sysconfig

    from jaxcollide.viewer import urdf_meshes
    from jaxcollide.viewer.meshes import Mesh
    from jaxcollide.viewer.server import Viewer

    share = os.path.join(sysconfig.get_paths()["purelib"], "cmeel.prefix", "share")
    urdf = f"{share}/example-robot-data/robots/ur_description/urdf/ur5_robot.urdf"
    meshes = urdf_meshes(urdf, "collision", [share])
    assert {"base_link", "shoulder_link", "upper_arm_link", "wrist_3_link"} <= set(meshes)
    for items in meshes.values():
        for m in items:
            assert m.vertices.shape[1] == 3 and np.all(np.isfinite(m.vertices))
            assert m.faces.max() < len(m.vertices) and m.T_frame_mesh.shape == (4, 4)
    with pytest.raises(ValueError, match="visual' or 'collision"):
        urdf_meshes(urdf, "both")
    # Meshes go on the frames of their links (here: a mesh of the tool frame of the tiny robot).
    box = shape_mesh(jc.Box([0, 0, 0], None, [0.05, 0.05, 0.05]))
    with Viewer(tiny, Q0, port=0, map_joints=None, evaluator=evaluator,
                meshes={"O4": [Mesh(box.vertices, box.faces, np.eye(4), (10, 200, 10))]}) as v:  # fmt: skip
        node = v.server.scene.get_handle_by_name(f"/meshes/f{tiny.frame_names.index('O4')}")
        assert node is not None
        assert np.allclose(node.position, v.snapshot.poses[tiny.frame_names.index("O4")][:3, 3])


def test_trajectory_file(traj_file, tmp_path):
    t = load_trajectory(traj_file, 4)
    assert t.success is True and t.clearance == 0.01 and t.duration == 2.0
    assert np.allclose(t.at(0.5), 0.5 * (t.q[0] + t.q[1]))
    assert np.allclose(t.at(99.0), t.q[-1])
    assert isinstance(t, Trajectory)


def _run(argv, capsys):
    rc = main(argv)
    err = capsys.readouterr().err.strip()
    return rc, err


@pytest.fixture
def busy_port():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen(1)
    yield s.getsockname()[1]
    s.close()


def test_bad_input_is_one_line_and_exit_2(capsys, tmp_path, traj_file, busy_port):
    garbage = tmp_path / "garbage.npz"
    garbage.write_bytes(b"not a zip file")
    no_q = tmp_path / "no_q.npz"
    np.savez(no_q, t=np.zeros(3))
    bad_shape = tmp_path / "bad_shape.npz"
    np.savez(bad_shape, q=np.zeros(3), t=np.zeros(3))
    nan = tmp_path / "nan.npz"
    np.savez(nan, q=np.full((2, 7), np.nan), t=np.arange(2.0))
    seven = tmp_path / "seven.npz"
    np.savez(seven, q=np.zeros((2, 7)), t=np.arange(2.0))
    four = str(traj_file)  # a 4-joint trajectory for the 7-joint paper arm
    cases = {
        ("--robot", "no_such_robot"): "no_such_robot",
        ("--deg", "1,2,x,4,5,6,7"): "--deg",
        ("--deg", "1,2,3"): "7 joints, got 3",
        ("--deg", "400,0,0,0,0,0,0"): "outside its limits",
        ("--trajectory", str(tmp_path / "missing.npz")): "no such file",
        ("--trajectory", str(tmp_path)): "directory",
        ("--trajectory", str(garbage)): "not a trajectory .npz",
        ("--trajectory", str(no_q)): "expected arrays 'q' and 't'",
        ("--trajectory", str(bad_shape)): "'q' must be (waypoints, joints)",
        ("--trajectory", str(nan)): "finite",
        ("--trajectory", four): "7 joints, the trajectory 4",
        ("--port", str(busy_port)): "in use",
        ("--port", "70000"): "--port",
        ("--export", str(tmp_path / "scene.png")): "ending in .html",
        ("--meshes", "visual"): "URDF robot only",
        ("--map-joints", "1,9"): "out of range",
        ("--map-joints", "2,2"): "must differ",
    }
    for args, message in cases.items():
        rc, err = _run(["view", *args], capsys)
        assert rc == 2, (args, err)
        assert len(err.splitlines()) == 1 and err.startswith("jaxcollide view: error:"), (args, err)
        assert message in err, (args, err)
    assert load_trajectory(seven, 7).q.shape == (2, 7)  # the same file with the right robot is fine


def test_importing_jaxcollide_does_not_import_viser():
    code = (
        "import sys, jaxcollide as jc; assert 'viser' not in sys.modules; assert callable(jc.view)"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
