"""Shared set-ups for the physics tests (SI units)."""
import math

import numpy as np

import taichidem as td

RADIUS = 50e-6
RHO, E_Y, NU = 7800.0, 2.1e9, 0.3
MASS = 4 / 3 * math.pi * RADIUS ** 3 * RHO


def steel(e=0.5, mu=0.0, name="steel", **kw):
    return td.Material(name, density=RHO, youngs_modulus=E_Y, poisson_ratio=NU, restitution=e, friction=mu, **kw)


def effective_modulus(E=E_Y, nu=NU, E2=None, nu2=None):
    E2 = E if E2 is None else E2
    nu2 = nu if nu2 is None else nu2
    return 1.0 / ((1 - nu ** 2) / E + (1 - nu2 ** 2) / E2)


def hertz_reference(m_eff, r_eff, e_eff, v0):
    """Elastic Hertz impact: (δ_max [m], F_max [N], contact time [s]); t_c uses the exact constant
    2 ∫_0^1 dx / sqrt(1 - x^{5/2}) = 2.94328..."""
    from scipy.integrate import quad
    dmax = (15 * m_eff * v0 ** 2 / (16 * e_eff * math.sqrt(r_eff))) ** 0.4
    fmax = 4.0 / 3.0 * e_eff * math.sqrt(r_eff) * dmax ** 1.5
    c = 2 * quad(lambda x: 1 / math.sqrt(1 - x ** 2.5), 0, 1, limit=200)[0]
    return dmax, fmax, c * dmax / v0


def peak_and_duration(t, d):
    """Peak of a sampled contact signal ``d`` (overlap [m] or force [N]; positive in contact), from the
    parabola through the three samples around the largest, and its duration [s] from the linearly
    interpolated zero crossings of ``d`` (meaningful for an overlap, negative outside the contact)."""
    t, d = np.asarray(t, float), np.asarray(d, float)
    k = int(np.argmax(d))
    y0, y1, y2 = d[k - 1], d[k], d[k + 1]
    peak = y1 - 0.125 * (y2 - y0) ** 2 / (y0 - 2 * y1 + y2)
    pos = d > 0
    i0 = int(np.argmax(pos))
    i1 = len(d) - 1 - int(np.argmax(pos[::-1]))
    assert i0 > 0 and i1 < len(d) - 1, "the contact must start and end inside the record"
    t_start = t[i0 - 1] + (t[i0] - t[i0 - 1]) * (-d[i0 - 1]) / (d[i0] - d[i0 - 1])
    t_end = t[i1] + (t[i1 + 1] - t[i1]) * d[i1] / (d[i1] - d[i1 + 1])
    return peak, t_end - t_start


class Recorder:
    """Operation keeping the positions and velocities of every step."""

    def __init__(self):
        self.t, self.x, self.v, self.w = [], [], [], []

    def __call__(self, sim):
        s = sim.snapshot()
        self.t.append(s["time"]); self.x.append(s["position"]); self.v.append(s["velocity"])
        self.w.append(s["angular_velocity"])


def multi_impact(cases, *, v0, wall, steps_per_contact=100, extra=1.6, record=False, model=None):
    """Independent impacts in one simulation (one compile). ``cases``: list of (e, mu, angle from the
    normal [rad]). Sphere–sphere: pairs approaching along x, separated along y; sphere–wall: spheres
    falling on the plane z = 0.2 mm. All at speed ``v0`` [m/s]. Returns (sim, recorder, reference)."""
    R = RADIUS
    m_eff, r_eff = (MASS, R) if wall else (MASS / 2, R / 2)
    ref = hertz_reference(m_eff, r_eff, effective_modulus(), v0)
    n = len(cases)
    L = max(2e-3, (n + 1) * 4 * R)
    sc = td.Scene(bounds=([0, 0, 0], [L, L, 2e-3]), gravity=(0, 0, 0))
    wmat = steel(0.5, 0.0, name="wall")
    if wall:
        sc.add_wall(td.geometry.WallPlane(origin=[0, 0, 0.2e-3], normal=[0, 0, 1]), material=wmat, name="floor")
    for k, (e, mu, ang) in enumerate(cases):
        mat = steel(e, mu, name=f"m{k}")
        vn, vt = v0 * math.cos(ang), v0 * math.sin(ang)
        gap = 0.1 * ref[2] * vn        # first touch after about a tenth of a contact time
        y = (k + 1) * 4 * R
        if wall:
            sc.add_particles(positions=[[1e-3, y, 0.2e-3 + R + gap]], radii=R, material=mat,
                             velocities=[[vt, 0, -vn]])
            sc.set_pair(mat, wmat, restitution=e, friction=mu)
        else:
            sc.add_particles(positions=[[1e-3 - R - gap / 2, y, 1e-3], [1e-3 + R + gap / 2, y, 1e-3]], radii=R,
                             material=mat, velocities=[[0.5 * vn, 0, 0.5 * vt], [-0.5 * vn, 0, -0.5 * vt]])
    dt = ref[2] / steps_per_contact
    sim = td.Simulation(sc, model or td.models.hertz_mindlin(), dt=dt)
    rec = Recorder()
    if record:
        sim.add_operation(rec, td.Every(steps=1))
    sim.run(steps=int((extra + 0.1) * steps_per_contact))
    return sim, rec, ref


def load_example(name: str):
    """Import ``examples/<name>.py`` as a module (the gallery scripts are not a package)."""
    import importlib.util
    import os
    path = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "examples", f"{name}.py")
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def faceted_roller(Rc, L, n, m, phase=0.0):
    """A closed faceted roller [m], axis along y through the origin: ``n`` facets around, ``m`` rows
    along the length (2 n m side triangles, each facet a planar quad cut along a diagonal) and fan caps;
    vertex columns at theta = 2 pi (i + phase) / n."""
    import trimesh
    th = 2 * np.pi * (np.arange(n) + phase) / n
    ys = np.linspace(-L / 2, L / 2, m + 1)
    V = np.array([[Rc * np.cos(t), y, Rc * np.sin(t)] for y in ys for t in th])
    F = []
    for j in range(m):
        for i in range(n):
            a, b = j * n + i, j * n + (i + 1) % n
            F += [[a, a + n, b], [b, a + n, b + n]]
    k0 = len(V)
    V = np.vstack([V, [[0, -L / 2, 0], [0, L / 2, 0]]])
    for i in range(n):
        F += [[k0, i, (i + 1) % n], [k0 + 1, m * n + (i + 1) % n, m * n + i]]
    return trimesh.Trimesh(V, np.array(F), process=False)


#: the head of a small TOML study: 50 µm steel spheres (E = 0.1 GPa) filling a 0.4 × 0.4 mm box to
#: 0.3 mm at a volume fraction of 0.25; a test appends its own [scene] keys and [run]/[output] tables
BOX_STUDY_HEAD = """[study]
seed = 2
[materials.steel]
density = 7800
youngs_modulus = "0.1 GPa"
poisson_ratio = 0.3
restitution = 0.5
friction = 0.5
[psd]
type = "Monodisperse"
diameter = "50 um"
[model]
normal = "NormalHertz"
damping = "DampingRestitution"
[scene]
builder = "box"
size = ["0.4 mm", "0.4 mm", "0.8 mm"]
fill_height = "0.3 mm"
volume_fraction = 0.25
material = "steel"
"""


def serial_then_parallel(sim, run):
    """``run(sim)`` on the serial block kernel, then again from the same start state on the parallel
    path, in one simulation (compiling is most of a test's time, and the engine does not depend on the
    path: ``Simulation.serial_steps``, set from an explicit ``serial_below``, picks it at every block).
    The second run starts from ``load_state_dict`` of the start state (a restored run continues bit for
    bit, tests/test_checkpoint.py). Returns the two snapshots; asserts that each run took only its own
    path."""
    assert sim.serial_steps and not sim._auto_path, "build it with serial_below above its size"
    start = sim.state_dict()
    snaps = []
    for serial in (True, False):
        if not serial:
            sim.load_state_dict(start)
        sim.serial_steps = serial
        before = dict(sim.step_paths)
        run(sim)
        took = {k: n - before.get(k, 0) for k, n in sim.step_paths.items()}
        assert took.get("serial", 0) > 0 and took.get("parallel", 0) == 0 if serial else \
            took.get("parallel", 0) > 0 and took.get("serial", 0) == 0, (serial, took)
        snaps.append(sim.snapshot())
    return snaps
