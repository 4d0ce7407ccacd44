"""Drawing of particle frames into a viser server (shared by the live and the replay viewer).

Internal module: everything here is used through :mod:`taichidem.app.viewer`. viser objects are passed
in; this module imports no viser at import time. A *view frame* is a plain dict::

    position (N, 3) float32 [m], radius (N,) float32 [m], speed (N,) float32 [m/s],
    material (N,) int32, coordination (N,) int32 or None, time [s], step,
    walls {name: (R (3, 3), t (3,) [m])}   (poses of the moving walls)
"""
from __future__ import annotations

import math
import threading

import numpy as np

SPHERE_LIMIT = 100_000      # up to this many shown particles: spheres with true radii (batched meshes)
POINT_LIMIT = 1_000_000     # above this many: decimate the float32 point cloud to this many points

COLOUR_MODES = ("speed", "radius", "material", "height", "coordination")

# viridis at 11 stops (matplotlib's table), interpolated linearly
_VIRIDIS = np.array([
    [68, 1, 84], [72, 36, 117], [65, 68, 135], [53, 95, 141], [42, 120, 142], [33, 145, 140],
    [34, 168, 132], [68, 191, 112], [122, 209, 81], [189, 223, 38], [253, 231, 37]], np.float32)
# a categorical palette (tab10) for materials
_TAB10 = np.array([
    [31, 119, 180], [255, 127, 14], [44, 160, 44], [214, 39, 40], [148, 103, 189], [140, 86, 75],
    [227, 119, 194], [127, 127, 127], [188, 189, 34], [23, 190, 207]], np.uint8)


def viridis(u: np.ndarray) -> np.ndarray:
    """Colours (N, 3) uint8 for values ``u`` in [0, 1] (clipped; NaN maps to grey)."""
    u = np.asarray(u, np.float32)
    bad = ~np.isfinite(u)
    x = np.clip(np.where(bad, 0.0, u), 0.0, 1.0) * (len(_VIRIDIS) - 1)
    i = np.minimum(x.astype(np.int64), len(_VIRIDIS) - 2)
    f = (x - i)[:, None]
    c = _VIRIDIS[i] * (1 - f) + _VIRIDIS[i + 1] * f
    c[bad] = 160.0
    return c.astype(np.uint8)


def unit_for(extent: float) -> tuple[str, float]:
    """Display unit for a scene ``extent`` [m]: the first of m, mm, µm in which it spans at least 1
    (three.js clip planes and float32 points behave best with coordinates of order 1 to 1000)."""
    for name, s in (("m", 1.0), ("mm", 1e3), ("µm", 1e6)):
        if extent * s >= 1.0:
            return name, s
    return "µm", 1e6


def colour_values(frame: dict, mode: str) -> tuple[np.ndarray, str]:
    """Scalar per particle for ``mode`` and a label with its unit."""
    if mode == "speed":
        return frame["speed"], "speed [m/s]"
    if mode == "radius":
        return frame["radius"] * 1e6, "radius [µm]"
    if mode == "height":
        return frame["position"][:, 2] * 1e3, "height z [mm]"
    if mode == "coordination":
        c = frame.get("coordination")
        if c is None:
            return np.full(len(frame["radius"]), np.nan, np.float32), "coordination (no contacts stored)"
        return c.astype(np.float32), "coordination number"
    raise ValueError(f"colour mode {mode!r} must be one of {COLOUR_MODES}")


def colours(frame: dict, mode: str, sel=None) -> tuple[np.ndarray, str]:
    """Colours (N, 3) uint8 of the particles (``sel``: index or mask of the shown ones) and a legend."""
    if mode == "material":
        m = frame["material"] if sel is None else frame["material"][sel]
        present = ", ".join(f"{k}" for k in np.unique(m)[:10])
        return _TAB10[np.mod(m, len(_TAB10))], f"material index ({present})"
    vals, label = colour_values(frame, mode)
    if sel is not None:
        vals = vals[sel]
    fin = vals[np.isfinite(vals)]
    if len(fin) == 0:
        return viridis(np.full(len(vals), np.nan)), label
    lo, hi = float(np.percentile(fin, 1)), float(np.percentile(fin, 99))
    if mode in ("speed", "coordination"):
        lo = 0.0
    if hi <= lo:
        hi = lo + (abs(lo) * 1e-6 + 1e-30)
    return viridis((vals - lo) / (hi - lo)), f"{label}: {lo:.3g} … {hi:.3g} (viridis, 1–99 %)"


def coordination(n: int, pairs: np.ndarray, touching: np.ndarray | None = None) -> np.ndarray:
    """Number of touching contacts of each of ``n`` particles from ``pairs`` (M, 2) (indices)."""
    p = np.asarray(pairs, np.int64).reshape(-1, 2)
    if touching is not None:
        p = p[np.asarray(touching, bool)]
    return np.bincount(p.ravel(), minlength=n)[:n].astype(np.int32)


def sphere_mesh():
    """Unit icosphere (42 vertices, 80 faces)."""
    t = (1.0 + 5 ** 0.5) / 2
    v = [[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t], [0, -1, -t], [0, 1, -t],
         [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]]
    f = [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2],
         [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5], [2, 4, 11],
         [6, 2, 10], [8, 6, 7], [9, 8, 1]]
    verts = [np.array(p, float) / np.linalg.norm(p) for p in v]
    cache = {}

    def mid(a, b):
        key = (min(a, b), max(a, b))
        if key not in cache:
            m = verts[a] + verts[b]
            verts.append(m / np.linalg.norm(m))
            cache[key] = len(verts) - 1
        return cache[key]

    faces = []
    for a, b, c in f:
        ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
        faces += [[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]
    return np.array(verts, np.float32), np.array(faces, np.uint32)


def quat_wxyz(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation matrix."""
    R = np.asarray(R, float)
    tr = np.trace(R)
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(max(1.0 + R[i, i] - R[j, j] - R[k, k], 1e-300))
        q = [0.0, 0.0, 0.0, 0.0]
        q[0] = (R[k, j] - R[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (R[j, i] + R[i, j]) / s
        q[1 + k] = (R[k, i] + R[i, k]) / s
    q = np.array(q)
    return q / np.linalg.norm(q)


class SceneView:
    """Particles, walls, colour/slab/camera controls of one viser server.

    ``walls``: list of ``(name, vertices (V, 3) body frame [m], faces (T, 3), moving)``;
    ``bounds``: (lo, hi) [m] of the domain (infinite entries allowed); ``follow``: name of the wall the
    "follow" camera tracks (the recoater), or None.
    """

    def __init__(self, server, *, walls, bounds, first: dict | None, follow: str | None = None,
                 has_coordination: bool = False, title: str = "taichidem"):
        self.server = server
        self.lock = threading.RLock()
        self.frame = None
        lo, hi = (np.asarray(bounds[0], float), np.asarray(bounds[1], float)) if bounds is not None else \
            (np.full(3, -np.inf), np.full(3, np.inf))
        if first is not None and len(first["radius"]):
            plo = first["position"].min(0) - first["radius"].max()
            phi = first["position"].max(0) + first["radius"].max()
        else:
            plo, phi = np.where(np.isfinite(lo), lo, -1e-3), np.where(np.isfinite(hi), hi, 1e-3)
        self.box = (np.where(np.isfinite(lo), np.maximum(lo, plo - 0.5 * (phi - plo)), plo),
                    np.where(np.isfinite(hi), np.minimum(hi, phi + 0.5 * (phi - plo)), phi))
        L = float(np.max(self.box[1] - self.box[0]))
        self.unit, self.s = unit_for(L)
        self.L = L
        self.sphere = sphere_mesh()
        self._kind = None        # "spheres" or "points"
        self._count = -1
        self._handle = None
        self._wall_handles = {}
        self._wall_centres = {}
        self.follow = follow
        self.n_shown = 0

        sc, gui = server.scene, server.gui
        sc.set_up_direction("+z")
        sc.configure_environment_map(None)
        sc.configure_default_lights(True, cast_shadow=False)
        sc.world_axes.visible = False
        gui.configure_theme(control_width="medium", show_share_button=False)
        self.status = gui.add_markdown(f"**{title}**", order=0)
        with gui.add_folder("Display", order=10):
            modes = list(COLOUR_MODES) if has_coordination else [m for m in COLOUR_MODES if m != "coordination"]
            self.colour = gui.add_dropdown("Colour by", tuple(modes), initial_value="speed")
            self.representation = gui.add_dropdown("Draw as", ("auto", "spheres", "points"), initial_value="auto",
                                                   hint=f"auto: spheres up to {SPHERE_LIMIT:,} particles, "
                                                        f"float32 points above, decimated above {POINT_LIMIT:,}")
            ylo, yhi = float(self.box[0][1] * self.s), float(self.box[1][1] * self.s)
            step = (yhi - ylo) / 200 if yhi > ylo else 1e-3
            self.clip = gui.add_checkbox("Slab (y range)", False, hint="show only particles with y in the range")
            self.slab = gui.add_multi_slider(f"y [{self.unit}]", min=ylo, max=yhi, step=step,
                                             initial_value=(ylo, yhi), min_range=step)
            self.show_walls = gui.add_checkbox("Walls", True)
            self.wall_opacity = gui.add_slider("Wall opacity", min=0.1, max=1.0, step=0.05, initial_value=0.6)
            self.legend = gui.add_markdown("")
        with gui.add_folder("Camera", order=11):
            self.presets = gui.add_button_group("View", ("Side", "Top", "Iso"))
            moving = [w[0] for w in walls if w[3]]
            opts = tuple(moving) if moving else ("(none)",)
            init = follow if follow in moving else opts[0]
            self.follow_box = gui.add_checkbox("Follow recoater", False, disabled=not moving)
            self.follow_wall = gui.add_dropdown("Recoater", opts, initial_value=init, disabled=not moving)
        for h in (self.colour, self.representation, self.clip, self.slab):
            h.on_update(lambda _e: self.redraw())
        self.show_walls.on_update(lambda _e: self._wall_style())
        self.wall_opacity.on_update(lambda _e: self._wall_style())
        self.presets.on_click(lambda e: self.camera(str(e.target.value).lower(), e.client))
        self.follow_box.on_update(lambda _e: self._follow())

        for name, V, F, mv in walls:
            V = np.asarray(V, float)
            if not len(V):
                continue
            # clip infinite/huge extents to the view box so the camera framing stays sensible
            h = sc.add_mesh_simple(f"/walls/{name}", (V * self.s).astype(np.float32), np.asarray(F, np.uint32),
                                   color=(150, 160, 175) if mv else (120, 120, 125), opacity=0.6,
                                   side="double", flat_shading=True)
            self._wall_handles[name] = h
            self._wall_centres[name] = 0.5 * (V.min(0) + V.max(0))
        pos, look, up = self._preset("iso")
        server.initial_camera.position = pos
        server.initial_camera.look_at = look
        server.initial_camera.up = up
        server.initial_camera.near = 1e-3 * L * self.s
        server.initial_camera.far = 1e3 * L * self.s
        server.on_client_connect(self._on_connect)
        if first is not None:
            self.update(first)

    # ------------------------------------------------------------------ camera
    def _centre(self):
        return 0.5 * (self.box[0] + self.box[1]) * self.s

    def _preset(self, name):
        c = self._centre()
        L = self.L * self.s
        if name == "side":
            return c + np.array([0.0, -1.6 * L, 0.05 * L]), c, (0.0, 0.0, 1.0)
        if name == "top":
            return c + np.array([0.0, -1e-3 * L, 1.6 * L]), c, (0.0, 0.0, 1.0)
        return c + np.array([0.45 * L, -1.1 * L, 0.6 * L]), c, (0.0, 0.0, 1.0)

    def camera(self, name, client=None):
        """Move the camera of ``client`` (None: every connected client) to a preset: side, top or iso."""
        pos, look, up = self._preset(name)
        clients = [client] if client is not None else list(self.server.get_clients().values())
        for cl in clients:
            with cl.atomic():
                cl.camera.up_direction = up
                cl.camera.look_at = look
                cl.camera.position = pos

    def _on_connect(self, client):
        client.camera.near = 1e-3 * self.L * self.s
        client.camera.far = 1e3 * self.L * self.s

    def _recoater_point(self):
        name = self.follow_wall.value
        if self.frame is None or name not in self._wall_centres:
            return None
        R, t = self.frame["walls"].get(name, (np.eye(3), np.zeros(3)))
        p = (np.asarray(R) @ self._wall_centres[name] + np.asarray(t)) * self.s
        return p if np.all(np.isfinite(p)) else None          # the wall is not in the scene now

    def _follow(self):
        if not self.follow_box.value:
            return
        p = self._recoater_point()
        if p is None:
            return
        for cl in self.server.get_clients().values():
            off = cl.camera.position - cl.camera.look_at
            with cl.atomic():
                cl.camera.look_at = p
                cl.camera.position = p + off

    # ------------------------------------------------------------------ walls
    def _wall_style(self):
        absent = self.__dict__.setdefault("_absent_walls", set())
        for name, h in self._wall_handles.items():
            h.visible = bool(self.show_walls.value) and name not in absent
            h.opacity = float(self.wall_opacity.value)

    def _move_walls(self, poses):
        # a NaN pose: the wall is not in the scene in this frame (put in later, or taken out): hidden
        absent = self.__dict__.setdefault("_absent_walls", set())
        for name, (R, t) in poses.items():
            h = self._wall_handles.get(name)
            if h is None:
                continue
            if not (np.all(np.isfinite(R)) and np.all(np.isfinite(t))):
                absent.add(name)
                h.visible = False
                continue
            if name in absent:
                absent.discard(name)
                h.visible = bool(self.show_walls.value)
            h.wxyz = quat_wxyz(R)
            h.position = np.asarray(t, float) * self.s

    # ------------------------------------------------------------------ particles
    def select(self, frame):
        """Indices of the particles shown (slab filter, then decimation above POINT_LIMIT)."""
        n = len(frame["radius"])
        idx = np.arange(n)
        if self.clip.value:
            y = frame["position"][:, 1] * self.s
            a, b = self.slab.value
            idx = idx[(y >= a) & (y <= b)]
        if len(idx) > POINT_LIMIT:
            idx = idx[:: int(math.ceil(len(idx) / POINT_LIMIT))]
        return idx

    def update(self, frame: dict):
        """Show ``frame`` (a view frame)."""
        with self.lock:
            self.frame = frame
            self.redraw()

    def redraw(self):
        with self.lock:
            fr = self.frame
            if fr is None:
                return
            idx = self.select(fr)
            n = len(idx)
            rep = self.representation.value
            kind = rep if rep != "auto" else ("spheres" if n <= SPHERE_LIMIT else "points")
            if kind == "spheres" and n > POINT_LIMIT:
                kind = "points"
            pos = (fr["position"][idx] * self.s).astype(np.float32)
            rad = (fr["radius"][idx] * self.s).astype(np.float32)
            col, legend = colours(fr, self.colour.value, idx)
            sc = self.server.scene
            with self.server.atomic():
                if n == 0:
                    if self._handle is not None:
                        self._handle.remove()
                    self._handle, self._kind, self._count = None, None, -1
                elif kind == self._kind and n == self._count and self._handle is not None:
                    h = self._handle
                    if kind == "spheres":
                        h.batched_positions = pos
                        h.batched_scales = rad
                        h.batched_colors = col
                    else:
                        h.points = pos
                        h.colors = col
                        h.point_size = float(2 * np.median(rad))
                else:
                    if self._handle is not None:
                        self._handle.remove()
                    if kind == "spheres":
                        V, F = self.sphere
                        q = np.zeros((n, 4), np.float32)
                        q[:, 0] = 1.0
                        self._handle = sc.add_batched_meshes_simple(
                            "/particles", V, F, q, pos, batched_scales=rad, batched_colors=col, lod="off",
                            cast_shadow=False, receive_shadow=False)
                    else:
                        self._handle = sc.add_point_cloud("/particles", pos, col, precision="float32",
                                                          point_size=float(2 * np.median(rad)),
                                                          point_shape="circle")
                    self._kind, self._count = kind, n
                self._move_walls(fr.get("walls", {}))
                self.n_shown = n
                self.legend.content = f"<sub>{legend}</sub>"
                dec = " (decimated)" if n < len(fr["radius"]) and not self.clip.value else ""
                self.status.content = (f"**t = {fr['time'] * 1e3:.3f} ms**, step {fr['step']}  \n"
                                       f"{len(fr['radius']):,} particles, {n:,} shown as {kind}{dec}; "
                                       f"units {self.unit}")
            self._follow()
