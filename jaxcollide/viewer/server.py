"""The interactive viewer: a viser server whose page shows a robot's collision bodies and their
distances, with one slider per joint.

:class:`Viewer` builds the scene once (a mesh per shape, attached to its frame) and on every change
of the configuration moves the frames, recolours the bodies and redraws the closest pair from one
:meth:`~jaxcollide.viewer.evaluate.Evaluator.at` call. Beside the robot, a joint-slice map
(:mod:`jaxcollide.viewer.slice_map`) marks the configuration; a click on it sets those two joints. A
trajectory (:mod:`jaxcollide.viewer.trajectory`) plays, pauses and scrubs in the panel, its
clearance plotted along it. :meth:`Viewer.export_html` writes the scene as one self-contained page
(viser's own client with the scene embedded; a trajectory becomes an animation there).

viser (the ``view`` extra) is imported here only; ``import jaxcollide`` does not import it.
"""

from __future__ import annotations

import errno
import math
import os
import socket
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from jaxcollide.viewer.evaluate import Evaluator, Snapshot
from jaxcollide.viewer.meshes import Mesh, shape_mesh
from jaxcollide.viewer.slice_map import SliceMap, make_slice_map
from jaxcollide.viewer.trajectory import Trajectory

# Scene node names.
ROBOT = "/robot"
MESHES = "/meshes"
CLOSEST = "/closest"
MAP = "/map"
# Samples of a trajectory's clearance plot, and frames per second of playback and of an export.
TRAJECTORY_SAMPLES = 128
PLAYBACK_FPS = 20
EXPORT_FPS = 10
SEGMENT_COLOR = (20, 20, 20)
MARKER_COLOR = (20, 20, 20)


def check_port(host: str, port: int) -> None:
    """OSError with a clear message when ``host:port`` cannot be listened on (in use, or a host
    that is not this machine's). viser would otherwise move on to the next free port silently."""
    if not 0 <= int(port) <= 65535:
        raise ValueError(f"port: expected 0..65535, got {port}")
    if port == 0:
        return
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except socket.gaierror as err:
        raise OSError(f"cannot listen on {host}:{port} (unknown host: {err.strerror})") from None
    family, kind, proto, _, addr = infos[0]
    with socket.socket(family, kind, proto) as s:
        # As asyncio's server does: a port in TIME_WAIT is free, one with a listener is not.
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(addr)
        except OSError as err:
            if err.errno == errno.EADDRINUSE:
                raise OSError(
                    f"port {port} on {host} is in use (another viewer?): choose another port, "
                    "or 0 for any free one"
                ) from None
            raise OSError(f"cannot listen on {host}:{port} ({err.strerror or err})") from None


def _wxyz(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation matrix (Shepperd's method, NaN-free)."""
    m = np.asarray(R, np.float64)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = (0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s)
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(max(1.0 + m[0, 0] - m[1, 1] - m[2, 2], 1e-300))
        q = ((m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s)
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(max(1.0 + m[1, 1] - m[0, 0] - m[2, 2], 1e-300))
        q = ((m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s)
    else:
        s = 2.0 * math.sqrt(max(1.0 + m[2, 2] - m[0, 0] - m[1, 1], 1e-300))
        q = ((m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s)
    q = np.asarray(q)
    return q / np.linalg.norm(q)


def _is_prismatic(robot, j: int) -> bool:
    return robot.kinematics.joint(robot.joint_names[j]).type == "prismatic"


def format_readout(snap: Snapshot, robot, note: str = "") -> str:
    """The panel's read-out (markdown): minimum distance and its pair, the deciding pair (least
    distance - threshold) with its distance and threshold, and the monitor's abort decision."""
    a, b = snap.closest_pair
    gap = np.where(np.isfinite(snap.distances), snap.distances - snap.thresholds, -np.inf)
    k = int(np.argmin(gap))
    ca, cb = robot.pair_names[k]
    lines = [
        f"**min distance** {snap.min_distance:.4f} m ({a}–{b})",
        f"**deciding pair** {ca}–{cb}: distance {snap.distances[k]:.4f} m, "
        f"threshold {snap.thresholds[k]:.4f} m",
    ]
    if snap.decision is not None:
        lines.append(f"**abort: {'YES' if snap.decision.abort else 'no'}**")
    if not snap.within_limits:
        lines.append("*outside the joint limits*")
    if note:
        lines.append(f"*{note}*")
    return "  \n".join(lines)


def status_line(snap: Snapshot, robot) -> str:
    """The read-out in one line, drawn above the robot (and the only read-out of an export)."""
    gap = np.where(np.isfinite(snap.distances), snap.distances - snap.thresholds, -np.inf)
    k = int(np.argmin(gap))
    a, b = snap.closest_pair
    ca, cb = robot.pair_names[k]
    text = (
        f"min {snap.min_distance:.4f} m ({a}–{b}) · deciding {ca}–{cb}: "
        f"{snap.distances[k]:.4f} m, threshold {snap.thresholds[k]:.4f} m"
    )
    if snap.decision is not None:
        text += f" · abort: {'YES' if snap.decision.abort else 'no'}"
    return text


class Viewer:
    """A robot in the browser: ``viewer.url`` serves the page until :meth:`close`.

    Args:
      robot: a :class:`~jaxcollide.robot.Robot`.
      q: ``(dof,)`` the configuration shown first (radians / metres; default: zeros, clipped to
        the limits; the trajectory's start when one is given).
      trajectory: a :class:`~jaxcollide.viewer.trajectory.Trajectory` to play.
      host, port: where to serve (port 0: any free port). A port in use is an OSError.
      control_period, margin: the monitor's period (s) and extra margin (m) for the thresholds.
      meshes: ``{link name: [Mesh, ...]}`` drawn beside the collision bodies
        (:func:`jaxcollide.viewer.meshes.urdf_meshes`).
      map_joints: the two 0-based joints of the map (None: no map). map_res: its cells per side.
      evaluator: an :class:`~jaxcollide.viewer.evaluate.Evaluator` to reuse (its compiled programs).
      environment_map: light the scene with viser's environment map (False: plain lights and no
        shadows, much faster where WebGL runs on the CPU, as in a headless browser).
    """

    def __init__(
        self,
        robot,
        q: Sequence[float] | None = None,
        *,
        trajectory: Trajectory | None = None,
        host: str = "127.0.0.1",
        port: int = 8080,
        control_period: float = 0.1,
        margin: float = 0.0,
        meshes: dict[str, list[Mesh]] | None = None,
        map_joints: Sequence[int] | None = (0, 1),
        map_res: int = 48,
        evaluator: Evaluator | None = None,
        environment_map: bool = True,
    ):
        self.robot = robot
        if trajectory is not None and trajectory.q.shape[1] != robot.dof:
            raise ValueError(
                f"trajectory: the robot has {robot.dof} joints, the trajectory {trajectory.q.shape[1]}"
            )
        if q is None:
            q = trajectory.q[0] if trajectory is not None else np.zeros(robot.dof)
            q = np.clip(q, robot.q_lower, robot.q_upper)
        q = np.asarray(q, np.float64).reshape(-1)
        if q.shape != (robot.dof,):
            raise ValueError(f"q: the robot has {robot.dof} joints, got {q.size} values")
        if not np.all(np.isfinite(q)):
            raise ValueError("q: joint values must be finite")
        if map_joints is not None:
            map_joints = tuple(int(j) for j in map_joints)
            if robot.dof < 2:
                map_joints = None
            elif (
                len(map_joints) != 2
                or len(set(map_joints)) != 2
                or not all(0 <= j < robot.dof for j in map_joints)
            ):
                raise ValueError(
                    f"map joints: expected two different joints in 1..{robot.dof}, got "
                    f"{[j + 1 for j in map_joints]}"
                )
        if int(map_res) < 2:
            raise ValueError(f"map resolution: expected at least 2 cells, got {map_res}")
        check_port(host, port)
        self.evaluator = evaluator or Evaluator(robot, control_period, margin)
        self.trajectory = trajectory
        self.map_joints = map_joints
        self.map_res = int(map_res)
        self._q = q.copy()
        self._lock = threading.RLock()
        self._syncing = False
        self._playing = False
        self._closed = False
        self._map: SliceMap | None = None
        self._map_q: np.ndarray | None = None
        self._map_pending = threading.Event()
        self.snapshot = self.evaluator.at(q)

        import viser

        self._viser = viser
        self.server = viser.ViserServer(host=host, port=port, label="jaxcollide", verbose=False)
        if port and self.server.get_port() != port:  # taken between the check and the start
            self.server.stop()
            raise OSError(f"port {port} on {host} is in use: choose another port, or 0")
        self.host, self.port = host, self.server.get_port()
        try:
            self._build_scene(meshes or {}, environment_map)
            self._build_gui()
            self._apply(self.snapshot)
            if self.map_joints is not None:
                self._recompute_map()
        except BaseException:
            self.server.stop()
            raise
        self._threads = [threading.Thread(target=self._map_worker, daemon=True)]
        if trajectory is not None:
            self._threads.append(threading.Thread(target=self._player, daemon=True))
        for t in self._threads:
            t.start()

    # ------------------------------------------------------------------------------------------
    # Public

    @property
    def url(self) -> str:
        """The page's address."""
        host = "127.0.0.1" if self.host in ("0.0.0.0", "") else self.host
        return f"http://{host}:{self.port}/"

    @property
    def q(self) -> np.ndarray:
        """The configuration shown (radians / metres)."""
        return self._q.copy()

    @property
    def readout(self) -> str:
        """The read-out text the panel shows now."""
        return self._readout.content

    def set_q(self, q: Sequence[float]) -> Snapshot:
        """Show configuration ``q``: sliders, bodies, colours, closest pair and read-out."""
        q = np.asarray(q, np.float64).reshape(-1)
        if q.shape != (self.robot.dof,):
            raise ValueError(f"q: the robot has {self.robot.dof} joints, got {q.size} values")
        with self._lock:
            self._q = q.copy()
            self._sync_sliders()
            return self._update()

    def wait_for_map(self, timeout: float = 60.0) -> bool:
        """Wait until the map matches the current configuration; False on timeout."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if self.map_joints is None or self._map_current():
                return True
            time.sleep(0.02)
        return False

    def export_html(self, path: str | os.PathLike, animate: bool | None = None) -> None:
        """Write the scene as one self-contained HTML page that opens without a server.

        With a trajectory (and ``animate`` not False) the page plays it, with a play/pause button
        and a time slider of its own; otherwise it shows the current configuration. The panel
        (sliders, read-out) is not part of the page: the read-out is the line above the robot.
        """
        animate = self.trajectory is not None if animate is None else bool(animate)
        if animate and self.trajectory is None:
            raise ValueError("animate: there is no trajectory to animate")
        with self._lock:
            if not animate:
                html = self.server.scene.as_html()
            else:
                q_before = self._q.copy()
                rec = self.server.get_scene_serializer()
                n = max(2, math.ceil(self.trajectory.duration * EXPORT_FPS) + 1)
                for k, s in enumerate(np.linspace(0.0, self.trajectory.duration, n)):
                    if k:
                        rec.insert_sleep(self.trajectory.duration / (n - 1))
                    self._q = self.trajectory.at(s)
                    self._update(map_marker_only=True)
                html = rec.as_html()
                self._q = q_before
                self._sync_sliders()
                self._update()
        Path(path).write_text(html)

    def serve_forever(self) -> None:
        """Block until interrupted (Ctrl-C), then close."""
        try:
            while not self._closed:
                time.sleep(0.5)
        except KeyboardInterrupt:
            pass
        finally:
            self.close()

    def close(self) -> None:
        """Stop the server and the background threads."""
        if self._closed:
            return
        self._closed = True
        self._playing = False
        self._map_pending.set()
        self.server.stop()

    def __enter__(self) -> Viewer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------------------------------------
    # The scene

    def _build_scene(self, meshes: dict[str, list[Mesh]], environment_map: bool) -> None:
        robot, scene = self.robot, self.server.scene
        scene.set_up_direction("+z")
        poses = self.snapshot.poses
        frames = sorted(set(int(f) for f in robot.body_frame))
        self._frames = {f: scene.add_frame(f"{ROBOT}/f{f}", show_axes=False) for f in frames}
        self._shapes: list[list[Any]] = []
        points = []
        opacity = 0.55 if meshes else 1.0
        for b, body in enumerate(robot.bodies):
            f = int(robot.body_frame[b])
            handles = []
            for k, s in enumerate(body.shapes):
                m = shape_mesh(s)
                handles.append(
                    scene.add_mesh_simple(
                        f"{ROBOT}/f{f}/b{b}s{k}",
                        m.vertices,
                        m.faces,
                        color=tuple(int(c) for c in self.snapshot.colors[b]),
                        opacity=opacity,
                        side="double",
                    )
                )
                T = poses[f]
                points.append(m.vertices.astype(np.float64) @ T[:3, :3].T + T[:3, 3])
            self._shapes.append(handles)
        self._mesh_frames = {}
        for link, items in meshes.items():
            frame = (
                link if link in robot.frame_names else ("world_urdf" if link == "world" else None)
            )
            if frame not in robot.frame_names:
                continue
            f = robot.frame_names.index(frame)
            self._mesh_frames[f] = scene.add_frame(f"{MESHES}/f{f}", show_axes=False)
            for k, m in enumerate(items):
                scene.add_mesh_simple(
                    f"{MESHES}/f{f}/m{k}",
                    m.vertices,
                    m.faces,
                    color=m.color or (200, 200, 200),
                    position=m.T_frame_mesh[:3, 3],
                    wxyz=_wxyz(m.T_frame_mesh[:3, :3]),
                )
        pts = np.concatenate(points)
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        self._size = float(max(np.linalg.norm(hi - lo), 0.1))
        self._centre = 0.5 * (lo + hi)
        size = self._size
        ground = float(lo[2])
        scene.add_grid("/grid", width=1.5 * size, height=1.5 * size, cell_size=size / 20,
                       section_size=size / 4, position=(self._centre[0], self._centre[1], ground),
                       shadow_opacity=0.0)  # fmt: skip
        if not environment_map:
            scene.configure_environment_map(None)
            scene.configure_default_lights(True, cast_shadow=False)
            # Without the map's light, soft light from all around keeps the far sides visible.
            scene.add_light_hemisphere("/lights/sky", intensity=1.5)
            scene.add_light_ambient("/lights/ambient", intensity=0.8)
        r = 0.012 * size
        self._seg = scene.add_line_segments(
            f"{CLOSEST}/segment", np.zeros((1, 2, 3), np.float32), colors=SEGMENT_COLOR,
            thickness=3.0, thickness_units="screen")  # fmt: skip
        self._dots = [
            scene.add_icosphere(f"{CLOSEST}/p{i}", radius=r, color=SEGMENT_COLOR) for i in range(2)
        ]
        self._label = scene.add_label(f"{CLOSEST}/label", "", anchor="bottom-left")
        self._status = scene.add_label("/readout", "", anchor="bottom-center")
        # The camera looks at the robot (and the map on its left) from the front, slightly above.
        view_dir = np.array([0.55, -1.0, 0.45])
        view_dir /= np.linalg.norm(view_dir)
        right = np.cross(-view_dir, [0.0, 0.0, 1.0])
        right /= np.linalg.norm(right)
        self._view_dir, self._right = view_dir, right
        left_edge = float((pts @ right).min())  # the robot's left end on the screen
        self._map_image = None
        if self.map_joints is not None:
            # The map stands left of the robot in a vertical plane facing the camera.
            self._map_w = 0.4 * size
            gap = 0.1 * size
            self._map_centre = self._centre + (left_edge - gap - 0.5 * self._map_w
                                               - float(self._centre @ right)) * right  # fmt: skip
            self._map_centre[2] = max(self._map_centre[2], ground + 0.6 * self._map_w)
            left_edge -= gap + self._map_w
        # Everything shown fits in the view: the camera stands back by the bounding sphere's radius
        # over the sine of half the field of view (75 degrees), looking at its centre.
        content = [pts]
        if self.map_joints is not None:
            corners = [self._map_centre + sx * 0.5 * self._map_w * right
                       + sz * 0.5 * self._map_w * np.array([0.0, 0.0, 1.0])
                       for sx in (-1, 1) for sz in (-1, 1)]  # fmt: skip
            content.append(np.stack(corners))
        content = np.concatenate(content)
        look = 0.5 * (content.min(axis=0) + content.max(axis=0))
        radius = float(np.linalg.norm(content - look, axis=1).max())
        look = look + 0.12 * radius * right  # the panel covers the page's right side
        self.camera = (look + 1.4 * radius * view_dir, look)
        self._status.position = look + np.array([0.0, 0.0, 0.7 * radius])
        self.server.initial_camera.position = tuple(float(v) for v in self.camera[0])
        self.server.initial_camera.look_at = tuple(float(v) for v in self.camera[1])
        if self.map_joints is not None:
            normal = np.cross(right, [0.0, 0.0, 1.0])  # vertical plane, towards the camera
            self._map_normal = normal if normal @ view_dir > 0 else -normal
            self._map_wxyz = _wxyz(np.stack([right, [0.0, 0.0, 1.0], self._map_normal], axis=1))
            self._map_marker = scene.add_icosphere(
                f"{MAP}/marker", radius=0.02 * self._map_w, color=MARKER_COLOR)  # fmt: skip
            self._map_cross = scene.add_line_segments(
                f"{MAP}/cross", np.zeros((2, 2, 3), np.float32), colors=MARKER_COLOR,
                thickness=1.5, thickness_units="screen")  # fmt: skip
            self._map_title = scene.add_label(
                f"{MAP}/title", "", position=self._map_centre + np.array([0, 0, 0.55 * self._map_w]),
                anchor="bottom-center")  # fmt: skip

    def _apply(self, snap: Snapshot) -> None:
        """Move, recolour and annotate the scene for ``snap``."""
        robot = self.robot
        for f, h in self._frames.items():
            T = snap.poses[f]
            h.position, h.wxyz = T[:3, 3], _wxyz(T[:3, :3])
        for f, h in self._mesh_frames.items():
            T = snap.poses[f]
            h.position, h.wxyz = T[:3, 3], _wxyz(T[:3, :3])
        for b, handles in enumerate(self._shapes):
            color = tuple(int(c) for c in snap.colors[b])
            for h in handles:
                h.color = color
        a, b = snap.closest_pair
        if snap.witness is not None:
            pa, pb = snap.witness
            self._seg.points = np.stack([pa, pb])[None].astype(np.float32)
            self._dots[0].position, self._dots[1].position = pa, pb
            self._label.position = 0.5 * (pa + pb)
        self._label.text = f"{a}–{b} {snap.min_distance:.4f} m"
        text = format_readout(snap, robot, self.evaluator.note)
        self._readout.content = text
        self._status.text = status_line(snap, robot)

    def _update(self, map_marker_only: bool = False) -> Snapshot:
        with self._lock:
            snap = self.evaluator.at(self._q)
            self.snapshot = snap
            with self.server.atomic():
                self._apply(snap)
                self._place_marker()
            if not map_marker_only and self.map_joints is not None and not self._map_current():
                self._map_pending.set()
            return snap

    # ------------------------------------------------------------------------------------------
    # The map

    def _map_current(self) -> bool:
        if self._map_q is None:
            return False
        others = [j for j in range(self.robot.dof) if j not in self.map_joints]
        return bool(np.array_equal(self._map_q[others], self._q[others]))

    def _recompute_map(self) -> None:
        with self._lock:
            q = self._q.copy()
            joints = self.map_joints
        m = make_slice_map(self.robot, joints, q, self.map_res, self.evaluator.thresholds,
                           cell=max(1, 192 // self.map_res))  # fmt: skip
        with self._lock:
            if joints != self.map_joints:
                return
            self._map, self._map_q = m, q
            h = self._map_w
            if self._map_image is None:
                self._map_image = self.server.scene.add_image(
                    f"{MAP}/image", m.image, render_width=h, render_height=h,
                    position=self._map_centre, wxyz=self._map_wxyz)  # fmt: skip
                self._map_image.on_click(self._on_map_click)
            else:
                self._map_image.image = m.image
            na, nb = (self.robot.joint_names[j] for j in joints)
            self._map_title.text = f"joint slice {na} × {nb} (click to set)"
            self._place_marker()

    def _place_marker(self) -> None:
        if self._map is None:
            return
        a, b = self.map_joints
        u, v = self._map.position_of(self._q[a], self._q[b])
        x, y = (
            (float(np.clip(u, 0, 1)) - 0.5) * self._map_w,
            (float(np.clip(v, 0, 1)) - 0.5) * self._map_w,
        )
        up, front = np.array([0.0, 0.0, 1.0]), 0.01 * self._map_w * self._map_normal
        c = self._map_centre + front
        h = 0.5 * self._map_w
        self._map_marker.position = c + x * self._right + y * up
        self._map_cross.points = np.stack([
            [c + x * self._right - h * up, c + x * self._right + h * up],
            [c - h * self._right + y * up, c + h * self._right + y * up],
        ]).astype(np.float32)  # fmt: skip

    def map_click(self, u: float, v: float) -> Snapshot:
        """What a click on the map at image coordinates ``(u, v)`` (0..1 from the lower left)
        does: set the map's two joints to the values there."""
        with self._lock:
            if self._map is None:
                raise ValueError("the map is not ready")
            qa, qb = self._map.joints_at(u, v)
            q = self._q.copy()
            q[self.map_joints[0]], q[self.map_joints[1]] = qa, qb
            return self.set_q(q)

    def _on_map_click(self, event) -> None:
        o, d = np.asarray(event.ray_origin), np.asarray(event.ray_direction)
        n = self._map_normal
        denom = float(d @ n)
        if abs(denom) < 1e-12:
            return
        p = o + (float((self._map_centre - o) @ n) / denom) * d - self._map_centre
        u = float(p @ self._right) / self._map_w + 0.5
        v = float(p[2]) / self._map_w + 0.5
        self.map_click(u, v)

    def _map_worker(self) -> None:
        while not self._closed:
            self._map_pending.wait()
            self._map_pending.clear()
            if self._closed:
                return
            if not self._map_current():
                try:
                    self._recompute_map()
                except Exception as err:  # keep serving: say so in the panel
                    self._readout.content += f"  \n*map failed: {err}*"

    # ------------------------------------------------------------------------------------------
    # The panel

    def _build_gui(self) -> None:
        robot, gui = self.robot, self.server.gui
        self._readout = gui.add_markdown("")
        self._sliders = []
        with gui.add_folder("Joints"):
            for j, name in enumerate(robot.joint_names):
                lo, hi = float(robot.q_lower[j]), float(robot.q_upper[j])
                if _is_prismatic(robot, j):
                    step, unit, conv = 0.001, "m", 1.0
                    lo, hi = (lo, hi) if math.isfinite(lo) and math.isfinite(hi) else (-1.0, 1.0)
                else:
                    step, unit, conv = 0.1, "°", 180.0 / math.pi
                    lo, hi = (
                        (lo, hi) if math.isfinite(lo) and math.isfinite(hi) else (-math.pi, math.pi)
                    )
                smin = math.ceil(lo * conv / step - 1e-9) * step
                smax = math.floor(hi * conv / step + 1e-9) * step
                value = float(np.clip(round(self._q[j] * conv / step) * step, smin, smax))
                s = gui.add_slider(f"{name} ({unit})", min=round(smin, 6), max=round(smax, 6),
                                   step=step, initial_value=round(value, 6))  # fmt: skip
                s.on_update(self._slider_callback(j, conv))
                self._sliders.append((s, conv, step))
        self._time = None
        if self.trajectory is not None:
            self._build_trajectory_gui()
        with gui.add_folder("Show"):
            boxes = [("collision bodies", [ROBOT]), ("closest pair", [CLOSEST, "/readout"])]
            if self._mesh_frames:
                boxes.append(("meshes", [MESHES]))
            if self.map_joints is not None:
                boxes.append(("map", [MAP]))
            for label, nodes in boxes:
                cb = gui.add_checkbox(label, initial_value=True)
                cb.on_update(self._visibility_callback(cb, nodes))

    def _slider_callback(self, j: int, conv: float):
        def on_update(event) -> None:
            if self._syncing:
                return
            with self._lock:
                self._q[j] = float(self._sliders[j][0].value) / conv
                self._update()

        return on_update

    def _visibility_callback(self, box, nodes):
        def on_update(event) -> None:
            for name in nodes:
                h = self.server.scene.get_handle_by_name(name)
                if h is not None:
                    h.visible = bool(box.value)

        return on_update

    def _sync_sliders(self) -> None:
        """Set every slider to ``self._q`` without triggering their updates."""
        self._syncing = True
        try:
            for j, (s, conv, step) in enumerate(self._sliders):
                v = round(round(self._q[j] * conv / step) * step, 6)
                s.value = float(np.clip(v, s.min, s.max))
        finally:
            self._syncing = False

    def _build_trajectory_gui(self) -> None:
        traj, gui = self.trajectory, self.server.gui
        times, qs = traj.samples(TRAJECTORY_SAMPLES)
        from jaxcollide.check import self_collision

        d = np.asarray(self_collision(self.robot, qs).distances, np.float64)
        thr = self.evaluator.thresholds
        k = np.argmin(np.where(np.isfinite(d), d - thr, -np.inf), axis=1)
        self.trajectory_clearance = (times, d.min(axis=1), thr[k])
        with gui.add_folder("Trajectory"):
            verdict = (
                "" if traj.success is None else ("verified" if traj.success else "NOT verified")
            )
            cert = (
                "" if not math.isfinite(traj.clearance) else f", certified {traj.clearance:.4f} m"
            )
            gui.add_markdown(
                f"{len(traj.q)} waypoints, {traj.duration:.2f} s {verdict}{cert}; "
                f"min distance along it {d.min():.4f} m"
            )
            self._play = gui.add_button("Play")
            self._play.on_click(lambda _: self._toggle_play())
            step = max(traj.duration / 1000.0, 1e-3)
            self._time = gui.add_slider("time (s)", min=0.0, max=max(traj.duration, step),
                                        step=step, initial_value=0.0)  # fmt: skip
            self._time.on_update(self._on_time)
            gui.add_uplot(
                data=(times, d.min(axis=1), thr[k]),
                series=(
                    {"label": "t (s)"},
                    {"label": "min distance (m)", "stroke": "#1f5eea", "width": 2},
                    {"label": "threshold (m)", "stroke": "#e41a1c", "dash": [6, 4]},
                ),
                title="clearance along the trajectory",
                scales={"x": {"time": False}},
                aspect=1.6,
            )

    def _on_time(self, event) -> None:
        if self._syncing:
            return
        with self._lock:
            self._q = self.trajectory.at(float(self._time.value))
            self._sync_sliders()
            self._update()

    def _toggle_play(self) -> None:
        self._playing = not self._playing
        self._play.label = "Pause" if self._playing else "Play"

    def play(self, playing: bool = True) -> None:
        """Start (or pause) the trajectory's playback."""
        if self.trajectory is None:
            raise ValueError("no trajectory to play")
        if self._playing != playing:
            self._toggle_play()

    def _player(self) -> None:
        last = time.monotonic()
        while not self._closed:
            time.sleep(1.0 / PLAYBACK_FPS)
            now = time.monotonic()
            if self._playing:
                t = float(self._time.value) + (now - last)
                if t >= self.trajectory.duration:  # loop
                    t = 0.0
                self._time.value = round(t / self._time.step) * self._time.step
            last = now
