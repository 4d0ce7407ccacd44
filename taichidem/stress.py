"""Stress cases for the run guards: ``python -m taichidem.stress [--quick | --full] [--json FILE]``.

Each case runs a scene where a DEM code is easily wrong without noticing, and reports what the guards
did against an analytic or exact reference:

``dt_restitution``  a sphere (steel, R = 50 um, E = 2.1 GPa) hits a plane at 1 m/s, e = 0.5, at dt =
                    f T_R for f = 0.1 .. 3 (T_R the Rayleigh time): the measured restitution against e.
                    Where the relative error exceeds ``E_BOUND`` (5 %) a guard must have fired: the dt
                    guard at build (default settings), and, run anyway with ``guards={"dt": "warn"}``,
                    what the running guards do.
``dt_bed``          80 spheres dropped into a box open at the top, at the same dt fractions: the number
                    of spheres lost; where any is lost a guard must have fired.
``materials``       very soft (E = 1 MPa) and very stiff (E = 200 GPa) beds at the automatic dt: no guard
                    fires, nothing is lost.
``wide_psd``        D90/D10 up to 10 (log-uniform radii) poured into a box: start state accepted, no guard.
``cohesion``        JKR cohesion at a Bond number of 1e3 (surface energy chosen from it): no guard at the
                    automatic dt; with E lowered 1e4-fold the overlap guard names the stiffness.
``insertion``       a pour growing to 10x the initial particle count by insert_particles.
``heap_at_rest``    (``--full`` only) a settled heap run for 1e6 steps: kinetic-energy and total-energy
                    drift at rest.

The functions return plain dicts (JSON-able); ``tests/test_stress.py`` runs fast variants in CI.
"""
import argparse
import json
import math
import sys
import time
import warnings

import numpy as np

import taichidem as td
from taichidem.geometry import WallBox, WallPlane
from taichidem.guards import RunGuardError
from taichidem.simulation import rayleigh_time

R = 50e-6
RHO, E_Y, NU = 7800.0, 2.1e9, 0.3
E_BOUND = 0.05
FRACTIONS_QUICK = (0.2, 1.0, 3.0)
FRACTIONS_FULL = (0.1, 0.2, 0.3, 0.4, 0.5, 1.0, 1.5, 2.0, 3.0)
#: the guard settings of the runs past the critical step: the dt guard warns instead of refusing
PAST_DT = {"dt": "warn"}


def _mat(E=E_Y, e=0.5, mu=0.3, name="steel", **kw):
    return td.Material(name, density=RHO, youngs_modulus=E, poisson_ratio=NU, restitution=e, friction=mu, **kw)


def t_rayleigh(E=E_Y, r=R):
    m = _mat(E)
    return rayleigh_time(r, RHO, m.shear_modulus, NU)


def _build(sc, model=None, **kw):
    """The Simulation; ``sim.dt_warned``: whether the dt guard warned (dt above the critical step)."""
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        sim = td.Simulation(sc, model or td.models.hertz_mindlin(), **kw)
    sim.dt_warned = any("exceeds the critical step" in str(x.message) for x in w)
    return sim


def _refused(sc, dt, model=None):
    """Whether the default settings refuse ``dt`` [s] at build (the dt guard's ``ValueError``; it is
    raised before any kernel is compiled)."""
    try:
        td.Simulation(sc, model or td.models.hertz_mindlin(), dt=dt)
    except ValueError as e:
        if "exceeds the critical step" in str(e):
            return True
        raise
    return False


def _run_guarded(sim, steps):
    """Run; returns (guard name or None, the error message or None)."""
    try:
        sim.run(steps=steps)
    except RunGuardError as e:
        return e.guard, str(e)
    return None, None


def dt_restitution(fraction, e=0.5, v0=1.0):
    """One sphere onto a plane at ``v0`` [m/s] with restitution ``e`` at dt = ``fraction`` T_R."""
    mat = _mat(e=e, mu=0.0)
    sc = td.Scene(bounds=([0, 0, -1e-3], [1e-3, 1e-3, 2e-3]), gravity=(0, 0, 0))
    sc.add_wall(WallPlane(origin=[0, 0, 0], normal=[0, 0, 1]), material=mat, name="floor")
    sc.add_particles(positions=[[5e-4, 5e-4, 1.05 * R]], radii=R, material=mat, velocities=[[0, 0, -v0]])
    dt = fraction * t_rayleigh()
    refused = _refused(sc, dt)
    sim = _build(sc, dt=dt, guards=PAST_DT)
    # long enough for the approach (0.05 R at v0) and a few contact times
    t_c = sim.dt_info["contact_time"]
    steps = int(math.ceil((0.05 * R / v0 + 4 * t_c) / dt)) + 1
    guard, msg = _run_guarded(sim, steps)
    s = sim.snapshot()
    if len(s["id"]) == 0:
        e_meas = float("nan")
    else:
        e_meas = float(s["velocity"][0, 2] / v0)
    err = abs(e_meas - e) / e if math.isfinite(e_meas) else float("inf")
    return {"case": "dt_restitution", "fraction": fraction, "dt_s": dt, "e": e, "e_measured": e_meas,
            "rel_error": err, "dt_refused": refused, "guard": guard, "dt_warning": sim.dt_warned, "message": msg,
            "steps_per_contact": t_c / dt, "dt_over_critical": dt / sim.dt_info["critical_dt"]}


def _box_bed(mat, n_side=(4, 4, 5), gap=0.2, radii=None, seed=0, gravity=(0.0, 0.0, -9.81), height=None):
    nx, ny, nz = n_side
    d = (2 + gap) * (R if radii is None else float(np.max(radii)))
    L = max(nx, ny) * d + 2 * R
    sc = td.Scene(bounds=([0, 0, 0], [L, L, height or 3 * nz * d + 4 * R]), gravity=gravity)
    sc.add_wall(WallBox(lo=[0, 0, 0], hi=[L, L, math.inf]), material=mat, name="box")
    g = np.stack(np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij"), -1).reshape(-1, 3)
    x = g * d + 0.5 * d + 0.5 * R
    # a jitter that breaks the lattice symmetry but keeps the gaps open
    x[:, :2] += np.random.default_rng(seed).uniform(0, 0.4 * gap * d / (2 + gap), (len(x), 2))
    sc.add_particles(positions=x, radii=R if radii is None else radii[: len(x)], material=mat)
    return sc


def dt_bed(fraction, duration=6e-4):
    """80 spheres dropped into a box under g = 1000 m/s² (they land after about 0.3 ms and bounce) for
    ``duration`` [s] at dt = ``fraction`` T_R: spheres lost, guard fired."""
    g = (0.0, 0.0, -1000.0)
    sc = _box_bed(_mat(), gravity=g)
    steps = int(math.ceil(duration / (fraction * t_rayleigh())))
    refused = _refused(sc, fraction * t_rayleigh())
    sim = _build(sc, dt=fraction * t_rayleigh(), guards=PAST_DT)
    guard, msg = _run_guarded(sim, steps)
    off = _build(_box_bed(_mat(), gravity=g), dt=fraction * t_rayleigh(), guards="off")
    off.run(steps=steps)
    return {"case": "dt_bed", "fraction": fraction, "dt_refused": refused, "guard": guard,
            "dt_warning": sim.dt_warned, "message": msg, "dt_over_critical": sim.dt / sim.dt_info["critical_dt"],
            "lost_without_guards": int(off.n_removed), "of": 80, "step": _step(msg)}


def _step(msg):
    return int(msg.split(" at step ")[1].split()[0]) if msg else None


def materials(steps=3000):
    """Touching lattices (loaded from the first step) of very soft and very stiff spheres."""
    out = []
    for E in (1e6, 2e11):
        sim = _build(_box_bed(_mat(E=E), gap=0.0))
        guard, msg = _run_guarded(sim, steps)
        out.append({"case": "materials", "E_Pa": E, "dt_s": sim.dt, "guard": guard, "message": msg,
                    "removed": int(sim.n_removed), "max_overlap_rel": _max_overlap(sim)})
    return out


def _max_overlap(sim):
    s = sim.snapshot(contacts=True)
    if not len(s["contact_overlap"]):
        return 0.0
    rr = s["radius"][s["contact_pairs"]].min(axis=1)
    return float(np.max(s["contact_overlap"] / rr))


def wide_psd(ratio=10.0, steps=3000):
    """Log-uniform radii with D90/D10 = ``ratio`` (the span b/a = ratio^(1/0.8) of a log-uniform
    distribution), largest R."""
    rng = np.random.default_rng(1)
    span = ratio ** 1.25
    radii = np.exp(rng.uniform(math.log(R / span), math.log(R), 80))
    sc = _box_bed(_mat(), radii=radii)
    sim = _build(sc)
    guard, msg = _run_guarded(sim, steps)
    return {"case": "wide_psd", "d90_d10": float(np.quantile(radii, 0.9) / np.quantile(radii, 0.1)),
            "guard": guard, "message": msg, "removed": int(sim.n_removed), "dt_s": sim.dt}


def cohesion(bond=1e3, steps=3000, soften=1.0):
    """JKR cohesion with the surface energy giving a Bond number Bo = F_pull-off / (m g) = ``bond``
    (pull-off 3 pi gamma R*, R* = R/2, the convention of ``models.NormalJKR``); ``soften``: the Young's
    modulus divided by it."""
    m = 4 / 3 * math.pi * R ** 3 * RHO
    gamma = bond * m * 9.81 / (3 * math.pi * 0.5 * R)
    mat = _mat(E=E_Y / soften, surface_energy=gamma)
    sc = _box_bed(mat, gap=0.02)
    model = td.models.ContactModel(normal=td.models.NormalJKR(), damping=td.models.DampingRestitution(),
                                   tangential=td.models.TangentialMindlin())
    sim = _build(sc, model)
    guard, msg = _run_guarded(sim, steps)
    return {"case": "cohesion", "bond": bond, "E_Pa": E_Y / soften, "surface_energy_J_m2": gamma,
            "guard": guard, "message": msg, "removed": int(sim.n_removed), "dt_s": sim.dt}


def insertion(growth=10, steps_between=400):
    mat = _mat()
    n0 = 16
    sc = _box_bed(mat, n_side=(4, 4, 1), height=(growth + 4) * 3 * R)
    sim = _build(sc, capacity=n0 * growth)
    L = float(sc.hi[0])
    rng = np.random.default_rng(2)
    guard = msg = None
    z = 6 * R
    while sim.n_particles < n0 * growth and guard is None:
        k = min(n0, n0 * growth - sim.n_particles)
        g = np.stack(np.meshgrid(np.arange(4), np.arange(4), indexing="ij"), -1).reshape(-1, 2)[:k]
        top = float(sim.snapshot()["position"][:, 2].max())
        z = top + 3 * R
        if z > sc.hi[2] - 2 * R:
            break
        x = np.column_stack([g * (L - 2 * R) / 4 + 1.5 * R + rng.uniform(0, 0.1 * R, (k, 2)), np.full(k, z)])
        sim.insert_particles(positions=x, radii=R, material=mat)
        guard, msg = _run_guarded(sim, steps_between)
    return {"case": "insertion", "initial": n0, "final": int(sim.n_particles), "target": n0 * growth,
            "guard": guard, "message": msg, "removed": int(sim.n_removed)}


def heap_at_rest(steps=1_000_000, settle=200_000):
    """A bed settled for ``settle`` steps, then ``steps`` more: kinetic energy and the drift of kinetic
    plus gravitational energy [J] relative to the potential energy above the floor."""
    sim = _build(_box_bed(_mat()))
    sim.run(steps=settle)
    g = sim._guards
    def energy():
        s = sim.snapshot()
        return float(0.5 * np.sum(s["mass"] * np.sum(s["velocity"] ** 2, 1)) + np.sum(s["mass"] * 9.81 * s["position"][:, 2])), s
    e0, s0 = energy()
    pe = float(np.sum(s0["mass"] * 9.81 * s0["position"][:, 2]))
    t = time.perf_counter()
    guard, msg = _run_guarded(sim, steps)
    e1, s1 = energy()
    return {"case": "heap_at_rest", "steps": steps, "guard": guard, "message": msg,
            "ke_end_J": sim.kinetic_energy(), "energy_drift_rel": (e1 - e0) / pe,
            "wall_s": time.perf_counter() - t, "checks": g.n_checks}


def run_all(full=False, progress=print):
    out = []
    fr = FRACTIONS_FULL if full else FRACTIONS_QUICK
    for f in fr:
        out.append(dt_restitution(f))
        progress(out[-1])
    for f in fr:
        out.append(dt_bed(f))
        progress(out[-1])
    for res in materials():
        out.append(res)
        progress(res)
    for ratio in ((3.0, 10.0) if full else (10.0,)):
        out.append(wide_psd(ratio))
        progress(out[-1])
    out.append(cohesion())
    progress(out[-1])
    out.append(insertion())
    progress(out[-1])
    if full:
        out.append(heap_at_rest())
        progress(out[-1])
    return out


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m taichidem.stress", description=__doc__.split("\n")[0])
    g = p.add_mutually_exclusive_group()
    g.add_argument("--quick", action="store_true", help="three dt fractions, no 1e6-step heap (default)")
    g.add_argument("--full", action="store_true", help="every dt fraction and the 1e6-step heap at rest")
    p.add_argument("--json", metavar="FILE", help="write the results as JSON")
    a = p.parse_args(argv)
    td.init(arch="cpu", precision="f64")
    t0 = time.perf_counter()
    res = run_all(full=a.full, progress=lambda r: print(json.dumps({k: v for k, v in r.items() if k != "message"}),
                                                     flush=True))
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(res, fh, indent=1)
    print(f"{len(res)} cases in {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
