"""Browser viewer (viser): live streaming from a running simulation and replay of HDF5 run files.

Live::

    from taichidem.app.viewer import ViewerOperation
    viewer = sim.add_operation(ViewerOperation(every=Every(steps=500), max_fps=10))
    sim.run(steps=100_000)          # open http://127.0.0.1:8080 in a browser meanwhile
    viewer.close()

Replay (``taichidem view run.h5``)::

    from taichidem.app.viewer import serve_replay
    serve_replay("run.h5")          # blocks; block=False returns a ReplayServer

Display: particles as spheres with their true radii up to 100 000 shown particles, a float32 point
cloud above, decimated above 1 000 000; colour by speed, radius, material, height (and coordination
number where contacts are available); walls drawn from their meshes and moved with their poses; a
y-slab selector to look inside the bed; camera presets (side, top, iso, follow the recoater). Lengths are
shown in m, mm or µm, whichever makes the scene span at least 1 unit (stated in the panel).

Security: viser has no authentication. Both servers bind 127.0.0.1 unless told otherwise and print
the SSH tunnel command to reach them from another machine; any other interface needs
``allow_remote=True`` (CLI ``--allow-remote``) and prints a warning, and raises ValueError otherwise.

viser is imported only when a server starts: ``import taichidem`` never imports it.
"""
from __future__ import annotations

import getpass
import ipaddress
import queue
import socket
import sys
import threading
import time as _time

import numpy as np

__all__ = ["ViewerOperation", "serve_replay", "ReplayServer", "check_host", "tunnel_command"]

_LOOPBACK_NAMES = ("localhost", "localhost.localdomain", "ip6-localhost", "ip6-loopback")


def _is_loopback(host: str) -> bool:
    h = str(host).strip().strip("[]").lower()
    if h in _LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(h).is_loopback
    except ValueError:
        return False


def check_host(host: str, allow_remote: bool = False) -> bool:
    """Validate a bind address. Returns True for a loopback address; a non-loopback one (``0.0.0.0``,
    a LAN address, a host name) raises ValueError unless ``allow_remote`` is true."""
    if _is_loopback(host):
        return True
    if not allow_remote:
        raise ValueError(f"viewer: refusing to bind host={host!r}: it is not a loopback address and viser has no "
                         f"authentication (anyone who reaches the port controls the viewer). Keep the default "
                         f"127.0.0.1 and use an SSH tunnel ({tunnel_command(8080)}), or pass allow_remote=True "
                         f"(CLI: --allow-remote) if the network is trusted.")
    return False


def tunnel_command(port: int) -> str:
    """The SSH command that forwards ``port`` of the simulation host's loopback to the same local port
    of the machine that runs the browser."""
    try:
        user = getpass.getuser()
    except Exception:  # pragma: no cover - no user name in the environment
        user = "user"
    return f"ssh -L {port}:127.0.0.1:{port} {user}@{socket.gethostname()}"


def _announce(what: str, host: str, port: int, loopback: bool, out=None) -> None:
    out = out or sys.stdout
    shown = "127.0.0.1" if host in ("0.0.0.0", "::") else host
    print(f"taichidem {what}: http://{shown}:{port}", file=out)
    if loopback:
        print(f"  bound to {host} only; from another machine tunnel with:  {tunnel_command(port)}\n"
              f"  then open http://127.0.0.1:{port}", file=out)
    else:
        print(f"WARNING: the viewer listens on {host}:{port} with NO authentication: anyone who can reach this "
              f"port can watch and control it. Prefer the default 127.0.0.1 with an SSH tunnel.", file=sys.stderr)


def _start_server(host: str, port: int, label: str):
    import viser  # optional dependency: imported only here
    return viser.ViserServer(host=host, port=int(port), label=label, verbose=False)


def _wall_meshes(entries, extent):
    """[(name, vertices, faces, moving)] from scene wall entries (``.name``, ``.wall``, ``.motion``)."""
    out = []
    for k, w in enumerate(entries):
        name = w.name or f"wall{k}"
        try:
            m = w.wall.trimesh(extent=extent)
        except Exception:       # a wall without a mesh is simply not drawn
            continue
        out.append((name, np.asarray(m.vertices, float), np.asarray(m.faces, np.int64), w.motion is not None))
    return out


def _default_follow(names):
    for key in ("blade", "roller", "recoater"):
        for n in names:
            if key in n.lower():
                return n
    return names[0] if names else None


# ====================================================================== live
class ViewerOperation:
    """Operation streaming a running simulation to a browser (``sim.add_operation(viewer)``).

    Parameters (keyword-only)
    ----------
    host, port: bind address (default 127.0.0.1:8080; port 0 picks a free port, see :attr:`port`).
    every: trigger (default ``Every(steps=200)``); used by ``Simulation.add_operation``.
    max_fps: at most this many frames per second [1/s] are copied and sent (None: no limit). A trigger
        that comes sooner, or finds the previous frame not yet drawn, is dropped: the run never waits.
    allow_remote: permit a non-loopback ``host`` (viser has no authentication).
    contacts: also copy the contact list on each frame and offer colouring by coordination number
        (costs a contact read-back per frame).
    follow: name of the wall the "follow recoater" camera tracks (default: a wall named like blade/roller).
    verbose: print the address and the SSH tunnel command.

    Counters: ``frames_pushed`` (frames handed to the server thread), ``frames_dropped``;
    ``frames_pushed + frames_dropped`` equals the number of times the trigger fired. ``frames_drawn``:
    frames the server thread has drawn. ``copy_time`` [s]: time the triggers spent copying state in the run's thread.
    """

    def __init__(self, *, host: str = "127.0.0.1", port: int = 8080, every=None, max_fps: float | None = 10.0,
                 allow_remote: bool = False, contacts: bool = False, follow: str | None = None,
                 verbose: bool = True):
        self._loopback = check_host(host, allow_remote)
        if every is None:
            from ..triggers import Every
            every = Every(steps=200)
        if max_fps is not None and not (max_fps > 0):
            raise ValueError(f"ViewerOperation: max_fps={max_fps} must be > 0 or None")
        self.trigger = every
        self.host, self._port = host, int(port)
        self.max_fps = None if max_fps is None else float(max_fps)
        self.contacts = bool(contacts)
        self.follow = follow
        self.verbose = verbose
        self.frames_pushed = 0
        self.frames_dropped = 0
        self.frames_drawn = 0
        self.copy_time = 0.0
        self.server = None
        self.view = None
        self._slot: queue.Queue = queue.Queue(maxsize=1)
        self._stop = threading.Event()
        self._thread = None
        self._last_push = -1e300
        self._moving = []
        self.error = None

    # ------------------------------------------------------------------ life cycle
    @property
    def port(self) -> int:
        """The port actually bound (after attach)."""
        return self.server.get_port() if self.server is not None else self._port

    @property
    def url(self) -> str:
        h = "127.0.0.1" if self.host in ("0.0.0.0", "::") else self.host
        return f"http://{h}:{self.port}"

    def attach(self, sim) -> None:
        """Start the server and its drawing thread (called by ``Simulation.add_operation``)."""
        if self.server is not None:
            raise RuntimeError("ViewerOperation: already attached")
        sc = sim.scene
        extent = (np.asarray(sc.lo, float), np.asarray(sc.hi, float))
        walls = _wall_meshes(sc.walls, extent)
        self._moving = [(k, w.name or f"wall{k}") for k, w in enumerate(sc.walls) if w.motion is not None]
        first = self._grab(sim)
        self.server = _start_server(self.host, self._port, "taichidem live")
        from ._viewer_scene import SceneView
        follow = self.follow or _default_follow([w[0] for w in walls if w[3]])
        self.view = SceneView(self.server, walls=walls, bounds=extent, first=first, follow=follow,
                              has_coordination=self.contacts, title="taichidem — live")
        self.frames_drawn += 1
        self.copy_time = 0.0        # count the copies made by triggers only (the first one compiles)
        self._thread = threading.Thread(target=self._serve, name="taichidem-viewer", daemon=True)
        self._thread.start()
        if self.verbose:
            _announce("live viewer", self.host, self.port, self._loopback)

    def _serve(self):
        period = 0.0 if self.max_fps is None else 1.0 / self.max_fps
        while not self._stop.is_set():
            try:
                fr = self._slot.get(timeout=0.1)
            except queue.Empty:
                continue
            t0 = _time.perf_counter()
            try:
                self.view.update(fr)
                self.frames_drawn += 1
            except Exception as exc:  # keep the run going; report on close
                self.error = exc
            dt = _time.perf_counter() - t0
            if period > dt:
                self._stop.wait(period - dt)

    def _grab(self, sim) -> dict:
        t0 = _time.perf_counter()
        if self.contacts:
            from ._viewer_scene import coordination
            s = sim.snapshot(contacts=True)
            x, v, r, m = s["position"], s["velocity"], s["radius"], s["material"]
            coord = coordination(len(r), s["contact_pairs"], s["contact_touching"])
        else:
            e = getattr(sim, "engine", None)
            try:          # fast path: only the four fields drawn, in storage order (no sort by id)
                n = sim.n_particles
                x, v, r, m = (e.x.to_numpy()[:n], e.v.to_numpy()[:n], e.r.to_numpy()[:n], e.mat.to_numpy()[:n])
            except AttributeError:
                s = sim.snapshot()
                x, v, r, m = s["position"], s["velocity"], s["radius"], s["material"]
            coord = None
        walls = {}
        for k, name in self._moving:
            p = sim.wall_pose(k)
            walls[name] = (np.asarray(p["R"], float), np.asarray(p["t"], float))
        fr = {"position": np.ascontiguousarray(x, np.float32), "radius": np.asarray(r, np.float32),
              "speed": np.linalg.norm(np.asarray(v, np.float32), axis=1), "material": np.asarray(m, np.int32),
              "coordination": coord, "time": float(sim.time), "step": int(sim.step), "walls": walls}
        self.copy_time += _time.perf_counter() - t0
        return fr

    def __call__(self, sim) -> None:
        """Trigger: copy the state and hand it to the server thread, or drop it (never blocks)."""
        now = _time.perf_counter()
        if (self.max_fps is not None and now - self._last_push < 1.0 / self.max_fps) or self._slot.full():
            self.frames_dropped += 1
            return
        try:
            self._slot.put_nowait(self._grab(sim))
        except queue.Full:  # pragma: no cover - single producer
            self.frames_dropped += 1
            return
        self._last_push = now
        self.frames_pushed += 1

    def show(self, sim, *, timeout: float = 10.0) -> None:
        """Draw the current state now and wait until it is drawn (e.g. at the end of a run). Not counted
        in ``frames_pushed``/``frames_dropped``."""
        if self.view is None:
            raise RuntimeError("ViewerOperation.show: not attached to a simulation")
        t_end = _time.perf_counter() + timeout
        while self._slot.full() and _time.perf_counter() < t_end:
            _time.sleep(0.01)
        with self.view.lock:
            self.view.update(self._grab(sim))
            self.frames_drawn += 1

    def wait(self):
        """Block (serving the last frame) until Ctrl-C."""
        try:
            while True:
                _time.sleep(1.0)
        except KeyboardInterrupt:
            pass

    def close(self) -> None:
        """Stop the drawing thread and the server."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
            self._thread = None
        if self.server is not None:
            self.server.stop()
            self.server = None

    def finalize(self, sim=None) -> None:
        """Called by ``Simulation.close()``: stop the server."""
        self.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


# ====================================================================== replay
class ReplayServer:
    """A replay of a run file in the browser (from :func:`serve_replay`): ``server`` (viser), ``run``
    (:class:`taichidem.io.Run`), ``view``, ``port``, ``url``; GUI handles ``frame_slider``,
    ``play_button``, ``speed``; :meth:`set_frame`, :meth:`stop`."""

    SPEEDS = ("1", "2", "5", "10", "20", "30")

    def __init__(self, run, *, host, port, loopback, verbose=True):
        self.run = run
        self.host = host
        self.frame_index = 0
        self.playing = False
        self._io = threading.Lock()
        self._stop = threading.Event()
        self.server = _start_server(host, port, "taichidem replay")
        walls = [(w.name, w.vertices, w.faces, bool(w.moving)) for w in run.walls]
        first = self._load(0) if run.n_frames else None
        from ._viewer_scene import SceneView
        moving = [w.name for w in run.walls if w.moving]
        self.view = SceneView(self.server, walls=walls, bounds=run.bounds, first=first,
                              follow=_default_follow(moving), has_coordination=bool(run.has_contacts),
                              title=f"taichidem — replay of {run.path.rsplit('/', 1)[-1]}")
        gui = self.server.gui
        nf = max(run.n_frames, 1)
        with gui.add_folder("Playback", order=1):
            self.frame_slider = gui.add_slider("Frame", min=0, max=max(nf - 1, 1), step=1, initial_value=0,
                                               disabled=nf < 2)
            self.play_button = gui.add_button("Play / pause")
            self.speed = gui.add_dropdown("Frames per second", self.SPEEDS, initial_value="5")
        self.frame_slider.on_update(lambda _e: self._show(int(self.frame_slider.value)))
        self.play_button.on_click(lambda _e: self.toggle())
        self._plots = []
        self._make_plots(gui)
        self._thread = threading.Thread(target=self._play_loop, name="taichidem-replay", daemon=True)
        self._thread.start()
        if verbose:
            _announce(f"replay of {run.path} ({run.n_frames} frames)", host, self.port, loopback)

    @property
    def port(self) -> int:
        return self.server.get_port()

    @property
    def url(self) -> str:
        h = "127.0.0.1" if self.host in ("0.0.0.0", "::") else self.host
        return f"http://{h}:{self.port}"

    def _load(self, k: int) -> dict:
        run = self.run
        with self._io:
            fr = run.frame(k, contacts=bool(run.has_contacts))
        coord = None
        if "contact_pairs" in fr:
            from ._viewer_scene import coordination
            coord = coordination(len(fr["radius"]), fr["contact_pairs"], fr["contact_touching"])
        walls = {}
        for w in run.walls:
            if w.moving and len(w.R) > k:
                walls[w.name] = (np.asarray(w.R[k], float), np.asarray(w.t[k], float))
        v = fr.get("velocity")
        speed = np.linalg.norm(v, axis=1).astype(np.float32) if v is not None else np.zeros(len(fr["radius"]), np.float32)
        return {"position": np.ascontiguousarray(fr["position"], np.float32), "radius": fr["radius"].astype(np.float32),
                "speed": speed, "material": fr["material"].astype(np.int32), "coordination": coord,
                "time": float(fr["time"]), "step": int(fr["step"]), "walls": walls}

    def _make_plots(self, gui):
        from viser import uplot
        run = self.run
        t = np.asarray(run.times, np.float64) * 1e3
        series = []
        for name, val in run.observables.items():
            a = np.asarray(val, np.float64)
            if a.ndim == 1 and len(a) == len(t) and not name.startswith("walls/"):
                series.append((name, a))
        for w in run.walls:
            f = run.observables.get(f"walls/{w.name}/force")
            if w.moving and f is not None and len(f) == len(t):
                series.append((f"|F| on {w.name} [N]", np.linalg.norm(np.asarray(f, np.float64), axis=1)))
        if len(t) < 2 or not series:
            return
        with gui.add_folder("Observables", order=2):
            for name, y in series[:6]:
                # scale tiny or huge values (energies of 1e-12 J) by a power of 1000 so the axis
                # labels (uPlot's default format) are readable; the factor is in the title
                f = np.abs(y[np.isfinite(y)])
                big = float(f.max()) if len(f) else 0.0
                ex = int(3 * np.floor(np.log10(big) / 3)) if big > 0 else 0
                if ex != 0:
                    y = y / 10.0 ** ex
                    name = f"{name} [×1e{ex}]"
                lo, hi = self._y_range(y)
                h = gui.add_uplot(
                    (t, y, self._marker(y, 0, hi)),
                    (uplot.Series(label="t [ms]"),
                     uplot.Series(label=name, stroke="#3070b0", width=1.5),
                     uplot.Series(label="frame", stroke="#d03020", width=0,
                                  points={"show": True, "size": 9, "fill": "#d03020"})),
                    title=name, scales={"x": {"time": False}, "y": {"auto": False, "range": [lo, hi]}},
                    aspect=2.0, legend={"show": False})
                self._plots.append((h, t, y, hi))

    @staticmethod
    def _y_range(y):
        """Fixed y range of a plot: the finite data padded by 5 % (tiny values like energies of 1e-12 J
        and constant series included)."""
        f = y[np.isfinite(y)]
        if len(f) == 0:
            return 0.0, 1.0
        lo, hi = float(f.min()), float(f.max())
        pad = 0.05 * (hi - lo) if hi > lo else max(0.05 * abs(lo), 1e-300)
        return lo - pad, hi + pad

    @staticmethod
    def _marker(y, k, hi):
        # the current-frame marker series: y[k] at k and, elsewhere, a value far above the fixed y
        # range (clipped, so not drawn). NaN gaps would poison uPlot's range and blank the plot.
        span = abs(hi) + 1.0
        m = np.full(len(y), hi + 1e6 * span)
        if 0 <= k < len(y) and np.isfinite(y[k]):
            m[k] = y[k]
        return m

    def _show(self, k: int):
        k = int(np.clip(k, 0, max(self.run.n_frames - 1, 0)))
        if not self.run.n_frames:
            return
        self.frame_index = k
        self.view.update(self._load(k))
        for h, t, y, hi in self._plots:
            h.data = (t, y, self._marker(y, k, hi))

    def set_frame(self, k: int) -> None:
        """Show frame ``k`` (through the slider, so every browser follows)."""
        if int(self.frame_slider.value) == int(k):
            self._show(int(k))
        else:
            self.frame_slider.value = int(k)

    def toggle(self) -> None:
        """Play or pause."""
        self.playing = not self.playing

    def _play_loop(self):
        while not self._stop.is_set():
            if self.playing and self.run.n_frames > 1:
                self.frame_slider.value = (int(self.frame_slider.value) + 1) % self.run.n_frames
                self._stop.wait(1.0 / float(self.speed.value))
            else:
                self._stop.wait(0.05)

    def wait(self) -> None:
        """Serve until Ctrl-C, then stop."""
        try:
            while not self._stop.is_set():
                _time.sleep(0.5)
        except KeyboardInterrupt:
            pass
        finally:
            self.stop()

    def stop(self) -> None:
        """Stop the server and close the run file."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
            self._thread = None
        if self.server is not None:
            self.server.stop()
            self.server = None
        self.run.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()


def serve_replay(path, *, host: str = "127.0.0.1", port: int = 8080, allow_remote: bool = False,
                 block: bool = True, verbose: bool = True) -> ReplayServer:
    """Replay the run file ``path`` (written by :class:`taichidem.io.WriterHDF5`) in the browser: frame
    slider, play/pause, playback speed, observables against time with the current frame marked.
    ``block=True`` serves until Ctrl-C; otherwise returns the running :class:`ReplayServer`
    (call ``.stop()``). Binds 127.0.0.1 unless ``allow_remote=True`` (port 0: a free port)."""
    loopback = check_host(host, allow_remote)
    from ..io import open_run
    run = open_run(path)
    try:
        rs = ReplayServer(run, host=host, port=port, loopback=loopback, verbose=verbose)
    except BaseException:
        run.close()
        raise
    if block:
        rs.wait()
    return rs
