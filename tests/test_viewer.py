"""Viewer (viser): bind-address policy, lazy import, live streaming cadence, and a replay server
rendered by a real headless Chromium (screenshots not blank and different between two frames)."""
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import urllib.request

import numpy as np
import pytest

import taichidem as td
from taichidem.app import viewer as V

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


def tiny_scene(n=50, seed=0):
    """50 spheres (35–45 µm) above a floor in a periodic strip, with a blade moving along +x."""
    from taichidem.geometry import WallBox, WallPlane
    from taichidem.geometry.motion import MotionLinear
    rng = np.random.default_rng(seed)
    mat = td.Material("steel", density=7800.0, youngs_modulus=2.1e9, poisson_ratio=0.3, restitution=0.5, friction=0.3)
    wm = mat.replace(name="wall")
    sc = td.Scene(bounds=([0, 0, 0], [1e-3, 0.5e-3, 1e-3]), periodic=(False, True, False))
    g = np.stack(np.meshgrid(np.arange(10), np.arange(5), np.arange(1)), -1).reshape(-1, 3)[:n]
    pos = (g + 0.5) * 1e-4 + [0, 0, 1e-4] + rng.normal(scale=1e-6, size=(n, 3))   # 10 µm of clearance: no start overlaps
    sc.add_particles(positions=pos, radii=rng.uniform(35e-6, 45e-6, n), material=mat,
                     velocities=rng.normal(scale=0.05, size=(n, 3)))
    sc.add_wall(WallPlane(origin=[0, 0, 0], normal=[0, 0, 1]), material=wm, name="floor")
    sc.add_wall(WallBox(lo=[-1.2e-4, -np.inf, 5e-5], hi=[-2e-5, np.inf, 4e-4], inside=False), material=wm,
                motion=MotionLinear([0.5, 0, 0]), name="blade")
    return sc


@pytest.fixture(scope="module")
def sim():
    return td.Simulation(tiny_scene(), td.models.hertz_mindlin())


@pytest.fixture(scope="module")
def run_file(sim, tmp_path_factory):
    from taichidem.io import WriterHDF5
    path = str(tmp_path_factory.mktemp("viewer") / "run.h5")
    assert sim.step == 0
    # At(...) fires for the last time at step 1000, so the closed writer is never called again
    w = sim.add_operation(WriterHDF5(path, trigger=td.At(range(100, 1001, 100))))
    sim.run(steps=1000)
    w.close()
    return path


# ---------------------------------------------------------------------- policy and import
def test_import_taichidem_does_not_import_viser():
    code = "import taichidem, taichidem.app, sys; assert 'viser' not in sys.modules, 'viser imported'"
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


def test_default_bind_is_loopback_and_remote_needs_the_flag(tmp_path, capsys):
    assert V.ViewerOperation().host == "127.0.0.1"
    import inspect
    assert inspect.signature(V.serve_replay).parameters["host"].default == "127.0.0.1"
    for host in ("0.0.0.0", "192.168.1.10", "::", "example.org"):
        with pytest.raises(ValueError, match="allow_remote"):
            V.ViewerOperation(host=host)
        with pytest.raises(ValueError, match="allow_remote"):
            V.serve_replay(tmp_path / "missing.h5", host=host)    # refused before the file is opened
    for host in ("127.0.0.1", "localhost", "::1", "127.0.0.5"):
        assert V.check_host(host) is True
    assert V.check_host("0.0.0.0", allow_remote=True) is False
    V._announce("test", "0.0.0.0", 8080, False)
    assert "NO authentication" in capsys.readouterr().err
    V._announce("test", "127.0.0.1", 8123, True)
    assert "ssh -L 8123:127.0.0.1:8123" in capsys.readouterr().out


# ---------------------------------------------------------------------- live
def test_live_streaming_cadence(sim, run_file):
    # run_file first: it writes steps 0–1000 of the same simulation (one compile for the module)
    view = V.ViewerOperation(port=0, every=td.Every(steps=50), max_fps=None, verbose=False)
    sim.add_operation(view)
    try:
        s0 = sim.step
        sim.run(steps=1000)
        triggers = (sim.step - s0) // 50
        assert view.frames_pushed + view.frames_dropped == triggers == 20
        assert view.frames_pushed >= 1
        view.show(sim)
        assert view.view.n_shown == sim.n_particles
        assert view.error is None
        html = urllib.request.urlopen(view.url, timeout=10).read().decode()
        assert "<html" in html.lower()
    finally:
        view.close()


def test_live_drops_instead_of_blocking():
    """A full slot, or a trigger sooner than 1/max_fps, drops the frame (no server needed)."""
    view = V.ViewerOperation(port=0, max_fps=1e-3, verbose=False)

    class S:            # a minimal simulation-like object for _grab's snapshot path
        time, step, n_particles = 0.0, 0, 3

        def snapshot(self):
            return {"position": np.zeros((3, 3)), "velocity": np.ones((3, 3)), "radius": np.ones(3),
                    "material": np.zeros(3, np.int32)}

    s = S()
    for _ in range(5):
        view(s)
    assert (view.frames_pushed, view.frames_dropped) == (1, 4)
    view.max_fps = None
    view(s)                                   # slot still holds the first frame: dropped
    assert (view.frames_pushed, view.frames_dropped) == (1, 5)
    view.finalize(s)                          # what Simulation.close() calls: must not raise


# ---------------------------------------------------------------------- replay in a real browser
def _screenshot(url, out, tries=3, timeout=60):
    """One headless-Chromium screenshot of ``url``.

    Chromium (Debian 12x) now and then hangs after a screenshot on a loaded 2-core CI machine (seen once
    in CI: the first shot took seconds, the second never returned in 120 s). Each try therefore runs in
    its own process group with a 60 s limit (a normal shot takes 3-10 s here), and a hung try is killed
    with its whole group (GPU/renderer children included) and retried with a fresh profile."""
    import signal
    last = None
    for _ in range(tries):
        d = tempfile.mkdtemp(prefix="chromium-")
        if os.path.exists(out):
            os.remove(out)
        p = subprocess.Popen([CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                              "--no-first-run", "--disable-background-networking", "--disable-component-update",
                              "--disable-sync", "--disable-dev-shm-usage", f"--user-data-dir={d}",
                              "--window-size=1024,768", "--virtual-time-budget=8000", f"--screenshot={out}", url],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
        try:
            p.wait(timeout=timeout)
        except subprocess.TimeoutExpired as e:
            last = e
        finally:
            try:
                os.killpg(p.pid, signal.SIGKILL)      # the group: renderer and GPU children too
            except ProcessLookupError:
                pass
            p.wait()
            shutil.rmtree(d, ignore_errors=True)
        if os.path.exists(out) and os.path.getsize(out) > 0:
            from PIL import Image
            return np.asarray(Image.open(out).convert("RGB"), np.float64)
    raise AssertionError(f"chromium gave no screenshot of {url} in {tries} tries of {timeout} s ({last!r})")


@pytest.mark.external
@pytest.mark.skipif(CHROMIUM is None, reason="chromium not installed (apt-get install -y chromium)")
def test_replay_served_and_rendered_by_chromium(run_file, tmp_path):
    rs = V.serve_replay(run_file, port=0, block=False, verbose=False)
    port = rs.port
    try:
        assert rs.run.n_frames == 11
        html = urllib.request.urlopen(rs.url, timeout=10).read().decode()
        assert "<html" in html.lower()
        rs.frame_slider.value = 0
        assert rs.frame_index == 0
        a = _screenshot(rs.url, str(tmp_path / "f0.png"))
        rs.frame_slider.value = rs.run.n_frames - 1          # server-side slider drives the frame
        assert rs.frame_index == rs.run.n_frames - 1
        assert rs.view.frame["step"] == 1000
        b = _screenshot(rs.url, str(tmp_path / "f1.png"))
    finally:
        rs.stop()
    for img in (a, b):
        assert img.shape == (768, 1024, 3)
        assert img.var() > 100.0, "blank screenshot"
    # the 3-D canvas (left of the control panel) changes between the two frames
    diff = np.abs(a[150:, :650] - b[150:, :650]).mean(axis=2)
    assert (diff > 30).mean() > 0.002, "frame 0 and the last frame render the same"
    with socket.socket() as s:      # torn down: the port no longer accepts connections
        assert s.connect_ex(("127.0.0.1", port)) != 0


# ---------------------------------------------------------------------- large particle counts
def test_large_counts_switch_to_points_and_decimate():
    """Spheres up to SPHERE_LIMIT shown particles, float32 points above, decimated to ≤ POINT_LIMIT."""
    import time

    import viser

    from taichidem.app import _viewer_scene as VS
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        view = VS.SceneView(server, walls=[], bounds=([0, 0, 0], [1e-2, 1e-2, 1e-2]), first=None)
        rng = np.random.default_rng(0)
        times = {}
        for n, kind, shown in ((20_000, "spheres", 20_000), (150_000, "points", 150_000),
                               (1_500_000, "points", 750_000)):
            fr = {"time": 0.0, "step": 0, "position": rng.uniform(0, 1e-2, (n, 3)),
                  "radius": np.full(n, 2e-5), "speed": rng.uniform(0, 0.1, n).astype(np.float32),
                  "material": np.zeros(n, np.int32), "walls": {}}
            t0 = time.perf_counter()
            view.update(fr)
            times[n] = time.perf_counter() - t0
            assert view._kind == kind and view.n_shown == shown
            # every 2nd particle of 1.5e6: ceil(1.5e6 / 1e6) = 2 → 750,000 ≤ POINT_LIMIT
            assert view.n_shown <= VS.POINT_LIMIT
            if kind == "points":
                assert view._handle.points.dtype == np.float32
        print("viewer update time [s]:", {k: round(v, 3) for k, v in times.items()})
    finally:
        server.stop()


def test_replay_plot_ranges_have_no_nan_and_cover_tiny_or_constant_series():
    """uPlot takes NaN into its range and then draws nothing: the marker series must be NaN-free and
    the fixed y range must contain the data (energies of 1e-12 J, a constant particle count)."""
    R = V.ReplayServer
    for y in (np.array([1e-12, 3e-12, 2e-12]), np.full(4, 448.0), np.array([0.0, np.nan, 1.0])):
        lo, hi = R._y_range(y)
        f = y[np.isfinite(y)]
        assert lo < f.min() <= f.max() < hi
        for k in range(len(y)):
            m = R._marker(y, k, hi)
            assert np.all(np.isfinite(m))
            shown = (m >= lo) & (m <= hi)             # only the current frame lies inside the range
            assert shown.sum() == (1 if np.isfinite(y[k]) else 0) and (not shown.any() or shown[k])
