"""The accelerator path (marker ``gpu_path``): short checks that run on whatever backend
``TAICHIDEM_ARCH`` names (CI runs them on Vulkan through Mesa's lavapipe, on the CPU) against analytic
answers, rigid-body identities and a CPU reference run in a subprocess.

On a GPU backend the engine uses the accelerator layout: half list with atomic reactions
(``EngineOptions.half_list_atomics``) and the parallel rebuild (atomic counting sort, block scans,
``EngineOptions.parallel_rebuild``). On the CPU these tests force that layout too, so that a CPU run checks the
same code. Each test builds one Simulation (lavapipe runs a step of a small scene in ~20-30 ms and a
compile in a few seconds), so the whole file stays around two minutes there.

Run: ``TAICHIDEM_ARCH=vulkan python -m pytest -q -m gpu_path tests``."""
import ast
import json
import math
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import taichi as ti

import taichidem as td
from taichidem import runtime
from taichidem.engine import EngineOptions
from taichidem.geometry import MotionLinear, WallMesh, WallPlane, builders
from helpers import MASS, RADIUS, effective_modulus, hertz_reference, peak_and_duration, steel

pytestmark = pytest.mark.gpu_path

ON_CPU = runtime.arch_name() == "cpu"


#: the accelerator layout on every backend (on GPU backends it is the default anyway)
LAYOUT = EngineOptions(half_list_atomics=True, parallel_rebuild=True)


def _check_layout(sim):
    e = sim.engine
    assert e.half and e.atomic_reactions and e.parallel_rebuild


def test_runs_on_the_requested_backend():
    """Taichi falls back to the CPU (with a warning only) when the requested accelerator is missing:
    then this subset would test nothing it is meant to."""
    want = os.environ.get("TAICHIDEM_ARCH", "cpu").lower()
    got = runtime.backend()
    if want == "cpu":
        assert got in ("x64", "arm64")
    elif want == "gpu":
        assert got in ("cuda", "vulkan", "metal", "opengl", "dx11", "amdgpu"), got
    else:
        assert got == want, f"TAICHIDEM_ARCH={want} but Taichi runs on {got}"
    assert runtime.is_gfx() == (got in ("vulkan", "metal", "opengl", "gles", "dx11", "dx12"))


# ------------------------------------------------------------------ field layout (the issue-23 root cause)
def test_gfx_layout_pads_align_every_member():
    """runtime.gfx_layout_pads: after padding, the size-sorted packing of the SPIR-V struct compiler puts
    every member at a multiple of its size and every block at a multiple of 8 bytes."""
    rng = np.random.default_rng(0)
    for _ in range(5000):
        sizes = [int(z) for z in rng.choice([1, 2, 4, 8], size=rng.integers(1, 6))]
        cells = int(rng.integers(1, 50))
        pads = runtime.gfx_layout_pads(sizes, cells)
        assert all(p in sizes or p == 4 for p in pads)
        off = 0
        for z in sorted(sizes + pads):
            assert off % z == 0, (sizes, cells, pads)
            off += z
        assert off % max(sizes) == 0 and off * cells % 8 == 0, (sizes, cells, pads)
    assert runtime.gfx_layout_pads([8], 3) == [] and runtime.gfx_layout_pads([4], 4) == []


def test_fields_of_odd_sizes_do_not_overlap():
    """Fields whose byte sizes are not multiples of 8 next to f64 and i32 ones: on the gfx backends
    (without runtime's padding) writing the f64 field overwrote the last i32 entry of its neighbour
    (taichi-dev/taichi#8803), and an i32 field after an odd i8 one overlapped it."""
    a = ti.field(ti.i32, 3)
    d = ti.field(ti.f64, 4)
    b = ti.field(ti.i8, 3)
    c = ti.field(ti.i32, 5)
    v = ti.Vector.field(3, ti.f32, 5)
    s = ti.field(ti.i32, ())
    q = ti.field(ti.f64, ())

    @ti.kernel
    def write():
        for i in range(3):
            a[i] = 10 + i
            b[i] = ti.cast(20 + i, ti.i8)
        for i in range(4):
            d[i] = 1.0 + i
        for i in range(5):
            c[i] = 30 + i
            v[i] = ti.Vector([1.0, 2.0, 3.0]) * i
        s[None] = 7
        q[None] = 0.5

    write()
    assert a.to_numpy().tolist() == [10, 11, 12]
    assert b.to_numpy().tolist() == [20, 21, 22]
    assert d.to_numpy().tolist() == [1.0, 2.0, 3.0, 4.0]
    assert c.to_numpy().tolist() == [30, 31, 32, 33, 34]
    assert np.array_equal(v.to_numpy(), np.outer(np.arange(5), [1.0, 2.0, 3.0]))
    assert s[None] == 7 and q[None] == 0.5
    assert a.shape == (3,) and b.shape == (3,) and v.shape == (5,)


# ------------------------------------------------------------------ Hertz impacts
class _Rec:
    def __init__(self):
        self.t, self.x, self.v, self.w, self.f = [], [], [], [], []

    def __call__(self, sim):
        s = sim.snapshot()
        self.t.append(s["time"]); self.x.append(s["position"]); self.v.append(s["velocity"])
        self.w.append(s["angular_velocity"]); self.f.append(s["force"])


def _impacts(cases, wall, v0=0.5, spc=50, extra=1.6):
    """helpers.multi_impact with the force recorded: (sim, recorder, Hertz reference at v0)."""
    R = RADIUS
    m_eff, r_eff = (MASS, R) if wall else (MASS / 2, R / 2)
    ref = hertz_reference(m_eff, r_eff, effective_modulus(), v0)
    L = max(2e-3, (len(cases) + 1) * 4 * R)
    sc = td.Scene(bounds=([0, 0, 0], [L, L, 2e-3]), gravity=(0, 0, 0))
    wmat = steel(0.5, 0.0, name="wall")
    if wall:
        sc.add_wall(WallPlane(origin=[0, 0, 0.2e-3], normal=[0, 0, 1]), material=wmat, name="floor")
    for k, (e, mu, ang) in enumerate(cases):
        mat = steel(e, mu, name=f"m{k}")
        vn, vt = v0 * math.cos(ang), v0 * math.sin(ang)
        gap = 0.1 * ref[2] * vn
        y = (k + 1) * 4 * R
        if wall:
            sc.add_particles(positions=[[1e-3, y, 0.2e-3 + R + gap]], radii=R, material=mat, velocities=[[vt, 0, -vn]])
            sc.set_pair(mat, wmat, restitution=e, friction=mu)
        else:
            sc.add_particles(positions=[[1e-3 - R - gap / 2, y, 1e-3], [1e-3 + R + gap / 2, y, 1e-3]], radii=R,
                             material=mat, velocities=[[0.5 * vn, 0, 0.5 * vt], [-0.5 * vn, 0, -0.5 * vt]])
    sim = td.Simulation(sc, td.models.hertz_mindlin(), dt=ref[2] / spc, engine_options=LAYOUT)
    _check_layout(sim)
    rec = _Rec()
    sim.add_operation(rec, td.Every(steps=1))
    sim.run(steps=int((extra + 0.1) * spc))
    return sim, rec, ref


ANGLE = math.radians(30.0)
CASES = [(1.0, 0.0, 0.0), (1.0, 0.3, ANGLE)]       # (e, mu, angle from the normal): head-on, oblique


@pytest.mark.parametrize("wall", [False, True], ids=["particle", "wall"])
def test_hertz_impacts_head_on_and_oblique(wall):
    sim, rec, _ = _impacts(CASES, wall)
    t, x, v, w, f = (np.array(a) for a in (rec.t, rec.x, rec.v, rec.w, rec.f))
    R = RADIUS
    m_eff, r_eff = (MASS, R) if wall else (MASS / 2, R / 2)
    for k, (e, mu, ang) in enumerate(CASES):
        vn = 0.5 * math.cos(ang)
        dmax, fmax, tc = hertz_reference(m_eff, r_eff, effective_modulus(), vn)
        if wall:
            d = R - (x[:, k, 2] - 0.2e-3)
            fn = f[:, k, 2]
            i = k
        else:
            i, j = 2 * k, 2 * k + 1
            dx = x[:, j] - x[:, i]
            dist = np.linalg.norm(dx, axis=1)
            d = 2 * R - dist
            fn = -np.einsum("ij,ij->i", f[:, i], dx / dist[:, None])     # repulsive force on i
        d_meas, tc_meas = peak_and_duration(t, d)
        f_meas, _ = peak_and_duration(t, np.where(d > 0, fn, -abs(fn).max()))
        # the 0.5 % at 50 steps per contact (the CPU gives 5e-5 on δ, the same on Vulkan)
        assert abs(d_meas / dmax - 1) < 5e-3, (k, d_meas, dmax)
        assert abs(f_meas / fmax - 1) < 5e-3, (k, f_meas, fmax)
        assert abs(tc_meas / tc - 1) < 5e-3, (k, tc_meas, tc)
        if mu == 0:
            # elastic and frictionless: the normal speed comes back (Verlet, 50 steps per contact: ~1e-4)
            vout = v[-1, i, 2] if wall else v[-1, j, 0] - v[-1, i, 0]
            assert abs(vout / vn - 1) < 2e-3, (k, vout, vn)
        # friction: |J_t| <= mu J_n; on the wall (fixed normal) the spin is the rigid-body answer of that
        # impulse at the contact point, |Δω| = 5 |Δv_t| / (2 R) (no rolling resistance); two spheres spin
        # alike (the same tangential impulse, opposite lever arm and sign)
        dvt = abs(v[-1, i, 0] - v[0, i, 0]) if wall else abs(v[-1, i, 2] - v[0, i, 2])
        jn = MASS * (2 * vn if wall else vn)
        assert MASS * dvt <= mu * jn * (1 + 1e-6) + 1e-30
        if wall:
            assert np.linalg.norm(w[-1, i]) == pytest.approx(2.5 * dvt / R, rel=1e-6, abs=1e-9)
        else:
            assert np.allclose(w[-1, i], w[-1, j], rtol=1e-9, atol=1e-12)
            assert np.linalg.norm(w[-1, i]) <= 2.5 * mu * jn / (MASS * R) * (1 + 1e-6) + 1e-12
        if mu > 0:
            assert dvt > 0.1 * 0.5 * math.sin(ang) and np.linalg.norm(w[-1, i]) > 0     # friction did act
    if not wall:
        p = (sim.snapshot()["mass"][:, None] * v[-1]).sum(0)
        assert np.abs(p).max() < 1e-12 * MASS * 0.5           # momentum conserved (exact antisymmetry)


# ------------------------------------------------------------------ a settling bed, against a CPU run
BED = textwrap.dedent("""
    import math, numpy as np, taichidem as td
    from taichidem.insertion import lattice_fill

    def build(**kw):
        L = 7e-3
        x, r = lattice_fill([0, 0, 0], [L, L, 9e-3], np.random.default_rng(0).uniform(0.8e-3, 1.2e-3, 200),
                            rng=1, periodic=(True, True, False))
        mat = td.Material("glass", density=2500, youngs_modulus=2e5, poisson_ratio=0.25, restitution=0.2,
                          friction=0.5, rolling_friction=0.3)
        rigid = td.Material("steel", density=7800, youngs_modulus=math.inf, poisson_ratio=0.3, restitution=0.2,
                            friction=0.5, rolling_friction=0.3)
        sc = td.Scene(bounds=([0, 0, 0], [L, L, 11e-3]), periodic=(True, True, False), gravity=(0, 0, -9.81))
        sc.add_particles(positions=x, radii=r, material=mat)
        sc.add_wall(td.geometry.WallPlane(origin=[0, 0, 0], normal=[0, 0, 1]), material=rigid, name="floor")
        return td.Simulation(sc, td.models.hertz_mindlin(rolling=td.models.RollingEPSD()), **kw)

    def stats(sim):
        s = sim.snapshot()
        m = s["mass"].sum()
        return {"n": int(sim.n_particles), "removed": int(sim.n_removed), "zmean": float(s["position"][:, 2].mean()),
                "zmin": float((s["position"][:, 2] - s["radius"]).min()),
                "ke_rel": float(sim.kinetic_energy() / (m * 9.81 * 1e-3)), "step": int(sim.step)}
""")
BED_STEPS = 1200


def _bed_module():
    ns = {}
    exec(compile(BED, "bed", "exec"), ns)
    return ns


@pytest.fixture(scope="module")
def bed():
    ns = _bed_module()
    sim = ns["build"](engine_options=LAYOUT)
    _check_layout(sim)
    z0 = float(sim.snapshot()["position"][:, 2].mean())
    sim.run(steps=BED_STEPS)
    return sim, ns["stats"](sim), z0


def test_settling_bed_comes_to_rest_like_the_cpu(bed):
    sim, st, z0 = bed
    assert st["n"] == 200 and st["removed"] == 0
    assert st["zmin"] > -0.05 * 0.4e-3                 # nobody crossed the floor (soft: 2.5 % overlaps)
    assert st["zmean"] < 0.6 * z0                      # it fell and compacted
    assert st["ke_rel"] < 0.05                         # near rest: KE below 5 % of M g (1 mm)
    # the same scene on the CPU backend (default CPU layout) in a subprocess
    code = BED + textwrap.dedent(f"""
        import json
        td.init(arch="cpu")
        sim = build()
        sim.run(steps={BED_STEPS})
        print("STATS" + json.dumps(stats(sim)))
    """)
    env = dict(os.environ, TAICHIDEM_ARCH="cpu")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    ref = json.loads(out.stdout.split("STATS")[-1])
    assert ref["n"] == st["n"] and ref["removed"] == 0
    # chaotic in detail (atomic sums in another order), the same bed in the mean: height within 2 %
    assert st["zmean"] == pytest.approx(ref["zmean"], rel=0.02), (st, ref)
    assert ref["ke_rel"] < 0.05


def test_checkpoint_round_trip_continues_identically(bed, tmp_path):
    from taichidem.io import save_checkpoint
    sim = bed[0]
    path = save_checkpoint(sim, tmp_path / "ck.npz")
    step0 = sim.step
    sim.run(steps=40)
    a = sim.snapshot(contacts=True)
    sim.restore(path)
    assert sim.step == step0
    sim.run(steps=40)
    b = sim.snapshot(contacts=True)
    assert len(a["contact_pairs"]) > 200                # a bed full of contacts with tangential history
    assert np.array_equal(a["id"], b["id"]) and np.array_equal(a["contact_pairs"], b["contact_pairs"])
    for k in ("position", "velocity", "angular_velocity"):
        if ON_CPU:
            assert np.array_equal(a[k], b[k]), k
        else:
            # float atomics may add a particle's contact forces in another order on an accelerator
            scale = np.abs(a[k]).max()
            assert np.allclose(a[k], b[k], rtol=0, atol=1e-9 * scale), k


# ------------------------------------------------------------------ a moving mesh wall
def test_moving_mesh_plate_pushes_spheres():
    """A plate mesh (a box) moving up at V hits two resting spheres: they leave at (1 + e) V (an
    infinitely heavy wall), with the mesh reaction's impulse equal to their momentum."""
    V, e = 0.05, 0.5
    mat = steel(e, 0.3, name="s")
    R = RADIUS
    sc = td.Scene(bounds=([-1e-3, -1e-3, -0.5e-3], [1e-3, 1e-3, 1.5e-3]), gravity=(0, 0, 0))
    plate = builders.plate_mesh(length=1.2e-3, width=1.2e-3, thickness=0.2e-3)
    plate.apply_translation([-0.6e-3, 0, 0])
    sc.add_wall(WallMesh.from_trimesh(plate, name="plate"), material=mat, motion=MotionLinear([0, 0, V]), name="plate")
    gap = 0.3e-6
    x0 = np.array([[-0.2e-3, 0.1e-3, R + gap], [0.25e-3, -0.2e-3, R + gap]])
    sc.add_particles(positions=x0, radii=R, material=mat)
    sim = td.Simulation(sc, td.models.hertz_mindlin(), impact_velocity=V, engine_options=LAYOUT)
    _check_layout(sim)
    tc = hertz_reference(MASS, R, effective_modulus(), V)[2]
    imp = np.zeros(3)

    def op(s):
        nonlocal imp
        imp += s.wall_reactions()["plate"][0] * s.dt

    sim.add_operation(op, td.Every(steps=1))
    sim.run(until=gap / V + 3 * tc)
    s = sim.snapshot()
    assert np.allclose(s["velocity"][:, 2], (1 + e) * V, rtol=1e-2), s["velocity"]
    assert np.abs(s["velocity"][:, :2]).max() < 1e-3 * V        # a flat face: no sideways push
    p = (s["mass"][:, None] * s["velocity"]).sum(0)
    assert np.allclose(-imp, p, rtol=1e-6, atol=1e-9 * np.abs(p).max())
    assert sim.wall_pose("plate")["t"][2] == pytest.approx(V * sim.time, abs=1.01 * V * sim.dt)


# ------------------------------------------------------------------ insertion and removal
def test_insertion_and_removal_during_a_run():
    """A sphere that leaves the box is removed (and logged); two spheres inserted mid-run on a head-on
    course collide elastically (equal masses, e = 1, no friction: they swap velocities)."""
    R = RADIUS
    mat = steel(1.0, 0.0, name="s")
    sc = td.Scene(bounds=([0, 0, 0], [1e-3, 1e-3, 1e-3]), gravity=(0, 0, 0))
    sc.add_particles(positions=[[0.5e-3, 0.5e-3, 1e-3 - 0.05 * R], [0.2e-3, 0.2e-3, 0.2e-3]], radii=R,
                     material=mat, velocities=[[0, 0, 5.0], [0, 0, 0]])
    sim = td.Simulation(sc, td.models.hertz_mindlin(), reserve=2, impact_velocity=1.0, engine_options=LAYOUT)
    _check_layout(sim)
    tc = hertz_reference(MASS / 2, R / 2, effective_modulus(), 1.0)[2]
    sim.run(until=0.1 * R / 5.0)                              # its centre left the box
    sim.run(steps=int(sim.skin / 2 / 5.0 / sim.dt) + 5)       # far enough for a rebuild to notice
    assert sim.n_particles == 1 and sim.n_removed == 1
    assert sim.removed[-1]["ids"].tolist() == [0]
    gap = 0.2 * R
    ids = sim.insert_particles(positions=[[0.5e-3 - R - gap / 2, 0.6e-3, 0.5e-3], [0.5e-3 + R + gap / 2, 0.6e-3, 0.5e-3]],
                               radii=R, material=mat, velocities=[[0.5, 0, 0], [-0.5, 0, 0]])
    assert ids.tolist() == [2, 3] and sim.n_particles == 3
    sim.run(until=sim.time + gap / 1.0 + 1.5 * tc)
    s = sim.snapshot()
    assert s["id"].tolist() == [1, 2, 3]
    assert s["velocity"][1, 0] == pytest.approx(-0.5, rel=2e-3)
    assert s["velocity"][2, 0] == pytest.approx(0.5, rel=2e-3)
    assert np.abs(s["velocity"][0]).max() == 0.0                # the resting one was never touched
    assert np.abs(s["velocity"][1:, 1:]).max() < 1e-9


# ------------------------------------------------------------------ the run guards' scan kernel
def _guarded(kind, z, velocities=None, mat=None, x=None):
    """Spheres of radius R on a floor at z = 0: a plane, or the top face of a closed mesh plate (a trimesh
    box 2 R thick), no gravity."""
    import trimesh
    R = RADIUS
    mat = mat or steel(0.5, 0.3, name="s")
    sc = td.Scene(bounds=([0, 0, -0.5e-3], [1e-3, 1e-3, 1e-3]), gravity=(0, 0, 0))
    if kind == "plane":
        sc.add_wall(WallPlane(origin=[0, 0, 0], normal=[0, 0, 1]), material=mat, name="floor")
    else:
        box = trimesh.creation.box(extents=[1e-3, 1e-3, 2 * R])
        box.apply_translation([5e-4, 5e-4, -R])
        sc.add_wall(WallMesh.from_trimesh(box, name="floor"), material=mat, name="floor")
    if x is None:
        x = np.column_stack([np.linspace(1e-4, 9e-4, len(z)), np.full(len(z), 5e-4), z])
    sc.add_particles(positions=x, radii=R, material=mat, velocities=velocities)
    return sc


@pytest.mark.parametrize("kind", ["plane", "mesh"])
def test_guard_scan_measures_wall_overlaps_exactly_and_fires_on_a_sphere_driven_into_the_floor(kind):
    """The run guards' one kernel (``guards.running._k_scan``) on this backend, first read at step 0
    where the engine holds the scene's positions: four spheres resting in the floor (a plane or a mesh
    plate) at overlaps of 0, 1, 2 and 4 % of R, a pair 3 R above it overlapping 3 % of R, a sphere clear
    of everything, and one touching the floor at 0.5 m/s downwards. The scan's wall overlap per
    particle is (R - z) / R exactly (-1: no wall in reach), the pair overlap 0.03, the speed 0.5 m/s,
    the positions the scene's. Outputs are float32: relative tolerance 1e-6 (float32 rounding is 6e-8).
    Then the run: the spheres are soft (E = 5 kPa), and Hertz stops the moving one at
    (15 m v^2 / (16 E* sqrt(R)))^(2/5) = 1.5 R deep, far past the 0.25 R limit of the overlap guard,
    which must stop the run naming the particle and the wall. (On the gfx backends a float64 vector
    built before the scan's loop once broke the whole kernel: it wrote nothing, every guard was silent.)"""
    R = RADIUS
    soft = td.Material("soft", density=7800.0, youngs_modulus=5e3, poisson_ratio=0.3, restitution=0.5,
                       friction=0.3)
    m = 4 / 3 * math.pi * R ** 3 * soft.density
    e_star = effective_modulus(soft.youngs_modulus, soft.poisson_ratio)
    assert (15 * m * 0.5 ** 2 / (16 * e_star * math.sqrt(R))) ** 0.4 / R > 1.0
    z = np.r_[R, 0.99 * R, 0.98 * R, 0.96 * R, 4 * R, 4 * R, 8 * R, R]
    x = np.column_stack([[1e-4, 2e-4, 3e-4, 4e-4, 6e-4, 6e-4 + 1.97 * R, 8e-4, 9e-4], np.full(8, 5e-4), z])
    v = np.zeros((8, 3))
    v[7, 2] = -0.5
    sim = td.Simulation(_guarded(kind, z, velocities=v, x=x, mat=soft), td.models.hertz_mindlin(),
                        engine_options=LAYOUT)
    _check_layout(sim)
    g = sim._guards
    g.check()
    n = sim.n_particles
    ids = g.po[g.buf][:n]
    order = np.argsort(ids)
    assert ids[order].tolist() == list(range(8))
    np.testing.assert_array_equal(g.xo[g.buf][:n][order], x)
    wo, wk = g.wo[:n][order], g.wk[:n][order]
    want = np.r_[(R - z[:4]) / R, -1, -1, -1, 0]
    np.testing.assert_allclose(wo, want, rtol=1e-6, atol=1e-6)
    assert wk.tolist() == [0, 0, 0, 0, -1, -1, -1, 0]
    assert float(g.fo[1]) == pytest.approx(0.03, rel=1e-6) and sorted(g.io[3:5].tolist()) == [4, 5]
    assert float(g.fo[0]) == pytest.approx(0.5, rel=1e-6) and int(g.io[2]) == 7
    assert int(g.io[0]) == 0
    with pytest.raises(td.guards.RunGuardError) as ei:
        sim.run(until=2 * R / 0.5)
    e = ei.value
    assert e.guard == "overlap" and e.particle_id == 7 and e.quantity == "overlap with wall 'floor' / radius"
    assert 0.25 < e.value < 1.6


def _runtime_vectors_before_loops(tree, text):
    """Statements at the top level of a ``@ti.kernel`` body (before or between its parallel loops) that
    build a ``ti.Vector`` / ``ti.Matrix`` from values known only when the kernel runs (arguments,
    field reads): ``(kernel, line, source)``. Python values (literals, attributes of ``self``) are
    constants that Taichi re-creates in every loop; the others become global temporaries."""
    found = []

    def runtime_value(node):
        for sub in ast.walk(node):
            if isinstance(sub, ast.Name) and sub.id not in ("ti", "self"):
                return True
            if isinstance(sub, ast.Subscript):
                return True
        return False

    for fn in ast.walk(tree):
        if not isinstance(fn, ast.FunctionDef):
            continue
        if not any(isinstance(d, ast.Attribute) and d.attr == "kernel" for d in fn.decorator_list):
            continue
        def parallel(st):
            # a loop at the kernel's top level is a parallel task unless it is unrolled (ti.static)
            it = st.iter if isinstance(st, ast.For) else None
            return it is not None and not (isinstance(it, ast.Call) and isinstance(it.func, ast.Attribute)
                                           and it.func.attr == "static")

        if not any(parallel(st) for st in fn.body):
            continue
        for st in fn.body:
            if not isinstance(st, (ast.Assign, ast.AnnAssign)) or st.value is None:
                continue
            for call in ast.walk(st.value):
                if (isinstance(call, ast.Call) and isinstance(call.func, ast.Attribute)
                        and call.func.attr in ("Vector", "Matrix", "vec2", "vec3", "vec4", "mat3")
                        and any(runtime_value(a) for a in call.args)):
                    found.append((fn.name, st.lineno, ast.get_source_segment(text, st)))
    return found


def test_no_kernel_builds_a_runtime_vector_before_its_parallel_loops():
    """Taichi 1.7 on the gfx backends: a float64 vector computed at the top level of a kernel from
    runtime values (arguments, fields) and used as a whole inside a parallel loop after a 4-byte
    temporary (e.g. ``n = e.n_particles[None]``) lands misaligned in the kernel's global temporaries,
    and the whole kernel then writes nothing (lavapipe; every output stayed as it was). Build such
    vectors inside the loop. A source check over the package, so that it runs on every backend; the
    checker itself is tested on the pattern it must find and on the constant form it must pass."""
    bad = textwrap.dedent('''
        @ti.kernel
        def k(gx: ti.f64, gz: ti.f64):
            n = cnt[None]
            g = ti.Vector([gx, 0.0, gz])
            h = ti.Vector(self.gravity, dt=self.real)
            for a in range(n):
                out[a] = g * a + h
        ''')
    assert [f[2] for f in _runtime_vectors_before_loops(ast.parse(bad), bad)] == ["g = ti.Vector([gx, 0.0, gz])"]
    root = os.path.join(os.path.dirname(td.__file__))
    hits = []
    for d, _, files in os.walk(root):
        for name in files:
            if name.endswith(".py"):
                p = os.path.join(d, name)
                text = open(p, encoding="utf-8").read()
                hits += [(os.path.relpath(p, root), *f) for f in _runtime_vectors_before_loops(ast.parse(text), text)]
    assert hits == [], hits
