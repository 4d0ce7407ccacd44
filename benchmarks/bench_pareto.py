"""Run time against error: time step, precision and Verlet skin vs accuracy.

Run:  python benchmarks/bench_pareto.py              # the full sweep (about 20 min of CPU on one core)
      python benchmarks/bench_pareto.py --quick      # a tiny subset (~80 s of CPU, 2 workers), results in
                                                     # benchmarks/cache/pareto_quick/
      python benchmarks/bench_pareto.py --part impact|spreading|report   # one part only / redo the report
      python benchmarks/bench_pareto.py --jobs 2     # two worker processes at a time (CPU time is measured
                                                     # per process, so the numbers do not depend on it)

What it does
  1. Impact test. One simulation holds many independent impacts of d = 30 µm steel-like spheres
     (E = 2.1 GPa, ν = 0.3, ρ = 7800 kg/m³, e = 0.5, μ = 0.5, the default model ``hertz_mindlin()``, no
     gravity): head-on sphere–plane impacts at 1 m/s, oblique sphere–plane impacts (normal 1 m/s,
     tangential 1 m/s × tan 72°, gross sliding) and head-on sphere–sphere pairs closing at 1 m/s. Each
     impact starts after a random free flight of 0.02–0.25 R, so impacts sample every phase of the
     time grid and the spheres travel far enough for the neighbour list to be rebuilt. Errors against
     the exact solution of the model's own normal law (Hertz + the calibrated, clipped damping; the
     dimensionless ODE of ``models/restitution.py`` solved by scipy to 1e-12): |e_meas − e|/e,
     |δ_max/δ_ref − 1|, |t_c/t_ref − 1| (δ and t from the positions of every step, interpolated), and for
     the oblique impacts the tangential restitution and spin against the gross-sliding closed form.
     Sweep: dt_fraction (dt = fraction × Rayleigh time) × f32/f64 × skin (× r_min). One subprocess per
     (precision, dt_fraction); inside it one Simulation per skin; the timed run is repeated
     (``load_state_dict`` back to t = 0, bit-identical) and the smallest CPU time is kept.
  2. Spreading. ``taichidem.spreading.demo_study(smoke=True)`` (448 spheres, blade at 0.2 m/s, 1 mm
     plate) with the demo's model ``hertz_mindlin(rolling=RollingEPSD())``, ``study.run(settle_time=0.02)``
     (settle + one stroke), one subprocess per run. Reference: dt_fraction 0.05, f64, skin 0.3 r_min,
     plus replicas of it with one heap particle moved by 1e-12 m (the chaos noise floor). Errors: |Δφ̄|
     (mean packing fraction of the layer over 10-90 % of the plate) and |ΔR_q|/R_q against the mean of
     the reference set, each also divided by the noise floor.
  3. Pareto fronts (CPU s vs error), the default settings marked; results in
     benchmarks/results/pareto.md (written by hand from the numbers), pareto_impact.json,
     pareto_spreading.json, pareto.png. Per-run results are cached in benchmarks/cache/pareto/ (ignored by
     git; delete it, or pass --force, to rerun).

Cost = CPU seconds (``time.process_time()``) of the timed run with ``td.init(arch="cpu", cpu_threads=1)``,
compile excluded (a one-step warm-up first). The machine is shared: wall time is noise, CPU time is not
(much); ``os.getloadavg()`` is recorded per run.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import subprocess
import sys
import time
import warnings

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
RESULTS = os.path.join(HERE, "results")

# ---------------------------------------------------------------------------------- impact parameters (SI)
R_IMP = 15e-6            # [m] sphere radius (d = 30 µm)
RHO = 7800.0             # [kg/m^3]
E_IMP = 2.1e9            # [Pa] (reduced modulus of seeds 001/004; real steel 211 GPa)
NU = 0.3
E_REST = 0.5             # coefficient of restitution
MU = 0.5                 # sliding friction (sphere-sphere and sphere-wall)
V0 = 1.0                 # [m/s] normal impact (closing) speed
THETA_OBL = math.radians(72.0)   # oblique impacts: angle from the normal; tan > 3.5 μ (1 + e): gross sliding
GAP_MIN, GAP_MAX = 0.02, 0.25    # free flight before touch, in units of R
Z_PLANE = 0.1e-3         # [m] the plane

IMPACT_DT = (0.02, 0.05, 0.1, 0.2, 0.3, 0.4, 0.5)
IMPACT_SKIN = (0.1, 0.3, 1.0)
SPREAD_REF = dict(dt=0.05, prec="f64", skin=0.3)
DEFAULT = dict(dt=0.2, prec="f64", skin=1.0)     # Simulation(dt="auto") defaults (simulation.py: skin r_min)


def spreading_configs():
    runs = []
    for prec in ("f64", "f32"):
        for dt in (0.1, 0.2, 0.3, 0.4):
            runs.append(dict(dt=dt, prec=prec, skin=0.3))
    for dt in (0.2, 0.4):
        for skin in (0.15, 0.6, 1.0):
            runs.append(dict(dt=dt, prec="f64", skin=skin))
    return runs


def _source_hash():
    """Hash of the taichidem sources this process imported (the package is edited by others meanwhile)."""
    import hashlib
    import taichidem
    root = os.path.dirname(taichidem.__file__)
    h = hashlib.sha1()
    for dp, _, fs in sorted(os.walk(root)):
        for f in sorted(fs):
            if f.endswith(".py"):
                with open(os.path.join(dp, f), "rb") as fh:
                    h.update(f.encode() + fh.read())
    return h.hexdigest()[:12]


# ================================================================================== reference solution
def damped_hertz_reference(C: float):
    """Exact impact of the model's normal law in the units δ0 = (m* v0²/K)^(2/5), t0 = δ0/v0 (see
    ``taichidem.models.restitution``): x'' = −max(x^1.5 + C √1.5 x^0.25 x', 0), x(0) = 0, x'(0) = 1.
    Returns (x_max, τ_contact, e) to ~1e-11."""
    from scipy.integrate import solve_ivp
    s = math.sqrt(1.5)

    def f(t, y):
        x, v = y
        xp = max(x, 0.0)
        return [v, -(xp ** 1.5 + C * s * xp ** 0.25 * v)]

    def ev_max(t, y):
        return y[1]
    ev_max.direction = -1

    def ev_clip(t, y):               # total force reaches zero (clipping starts): free flight after
        xp = max(y[0], 0.0)
        return xp ** 1.5 + C * s * xp ** 0.25 * y[1] if t > 1e-6 else 1.0
    ev_clip.terminal = True
    ev_clip.direction = -1

    def ev_zero(t, y):
        return y[0] if t > 1e-6 else 1.0
    ev_zero.terminal = True
    ev_zero.direction = -1

    sol = solve_ivp(f, (0.0, 50.0), [0.0, 1.0], method="DOP853", rtol=1e-12, atol=1e-14,
                    events=(ev_max, ev_clip, ev_zero), dense_output=False)
    xmax = float(sol.y_events[0][0][0])
    if len(sol.t_events[1]):
        t1, (x1, v1) = float(sol.t_events[1][0]), sol.y_events[1][0]
        return xmax, t1 + x1 / (-v1), float(-v1)
    t1, (x1, v1) = float(sol.t_events[2][0]), sol.y_events[2][0]
    return xmax, t1, float(-v1)


# ================================================================================== impact worker
def impact_layout(scale: float, rng):
    """Positions, velocities and bookkeeping of the impacts. ``scale`` 1: 400 head-on wall, 200 oblique
    wall, 200 sphere pairs (1000 spheres, 800 impacts)."""
    R = R_IMP
    s_lat = 2.8 * R                       # lateral spacing: inside the cut-off only for the 1.0 R skin
    nA = (max(2, int(round(20 * math.sqrt(scale)))),) * 2
    nB = (max(1, int(round(10 * math.sqrt(scale)))), max(2, int(round(20 * math.sqrt(scale)))))
    nC = (max(2, int(round(20 * math.sqrt(scale)))), max(1, int(round(10 * math.sqrt(scale)))))
    X, V, kind = [], [], []
    vt = V0 * math.tan(THETA_OBL)
    x0 = 20 * R
    # A: head-on sphere-plane
    for i in range(nA[0]):
        for j in range(nA[1]):
            g = rng.uniform(GAP_MIN, GAP_MAX) * R
            X.append([x0 + i * s_lat, 10 * R + j * s_lat, Z_PLANE + R + g]); V.append([0, 0, -V0]); kind.append(0)
    xB = x0 + nA[0] * s_lat + 10 * R
    for i in range(nB[0]):
        for j in range(nB[1]):
            g = rng.uniform(GAP_MIN, GAP_MAX) * R
            X.append([xB + i * 6 * R, 10 * R + j * s_lat, Z_PLANE + R + g]); V.append([vt, 0, -V0]); kind.append(1)
    xC = xB + nB[0] * 6 * R + 20 * R
    zC = Z_PLANE + 10 * R
    pairs = []
    for j in range(nC[0]):
        for k in range(nC[1]):
            g = rng.uniform(GAP_MIN, GAP_MAX) * R
            a = len(X)
            X.append([xC - R - g / 2, 10 * R + j * s_lat, zC + k * s_lat]); V.append([0.5 * V0, 0, 0]); kind.append(2)
            X.append([xC + R + g / 2, 10 * R + j * s_lat, zC + k * s_lat]); V.append([-0.5 * V0, 0, 0]); kind.append(3)
            pairs.append((a, a + 1))
    X, V = np.array(X), np.array(V)
    lo = X.min(0) - 10 * R
    lo[2] = 0.0
    hi = X.max(0) + 10 * R + np.array([vt * 30e-6, 0, 0])
    return X, V, np.array(kind), pairs, lo, hi


def _impact_refs(sim, td):
    from taichidem.models.restitution import damping_coefficient
    C = float(damping_coefficient(E_REST)[0])
    xmax, tauc, e_ref = damped_hertz_reference(C)
    pairs = sim.scene.pair_properties()
    out = {"C": C, "x_max": xmax, "tau_c": tauc, "e_ode": e_ref,
           "x_max_elastic": 1.25 ** 0.4, "tau_c_elastic": 2.943275 * 1.25 ** 0.4}
    m = 4 / 3 * math.pi * R_IMP ** 3 * RHO
    for name, (mi, mj, ms, rs) in {"wall": (0, 1, m, R_IMP), "pair": (0, 0, m / 2, R_IMP / 2)}.items():
        E = pairs[mi][mj]["effective_modulus"]
        K = 4 / 3 * E * math.sqrt(rs)
        d0 = (ms * V0 ** 2 / K) ** 0.4
        out[name] = {"E_eff": E, "m_eff": ms, "R_eff": rs, "delta_max": d0 * xmax, "t_c": d0 / V0 * tauc,
                     "delta_max_elastic": d0 * out["x_max_elastic"], "t_c_elastic": d0 / V0 * out["tau_c_elastic"]}
    return out


def _contact_measure(t, d):
    """(δ_max, contact duration) per column of d (steps, impacts) [m, s]; NaN where not complete."""
    n = d.shape[1]
    dm, tc = np.full(n, np.nan), np.full(n, np.nan)
    for c in range(n):
        y = d[:, c]
        k = int(np.argmax(y))
        pos = y > 0
        if k < 1 or k >= len(y) - 1 or not pos.any():
            continue
        y0, y1, y2 = y[k - 1], y[k], y[k + 1]
        den = y0 - 2 * y1 + y2
        dm[c] = y1 - 0.125 * (y2 - y0) ** 2 / den if den < 0 else y1
        i0 = int(np.argmax(pos))
        i1 = len(y) - 1 - int(np.argmax(pos[::-1]))
        if i0 < 1 or i1 >= len(y) - 1 or not pos[i0:i1 + 1].all():
            continue
        ts = t[i0 - 1] + (t[i0] - t[i0 - 1]) * (-y[i0 - 1]) / (y[i0] - y[i0 - 1])
        te = t[i1] + (t[i1 + 1] - t[i1]) * y[i1] / (y[i1] - y[i1 + 1])
        tc[c] = te - ts
    return dm, tc


def _impact_scene(td, lo, hi, X, V, steel, wmat):
    sc = td.Scene(bounds=(lo, hi), gravity=(0, 0, 0))
    sc.add_wall(td.geometry.WallPlane(origin=[0, 0, Z_PLANE], normal=[0, 0, 1]), material=wmat, name="floor")
    sc.add_particles(positions=X, radii=R_IMP, material=steel, velocities=V)
    sc.set_pair(steel, wmat, restitution=E_REST, friction=MU)
    return sc


def _set_dt(sim, st0, dt):
    """Change the time step of a built Simulation (bench only: the engine reads dt from a field, so this
    needs no recompile; checked bitwise against a fresh Simulation by the worker)."""
    sim.dt = float(dt)
    sim.engine.dt[None] = float(dt)
    st0["scalars"]["dt"] = float(dt)
    sim.load_state_dict(st0)


def impact_worker(args):
    import taichidem as td
    from taichidem.simulation import hertz_contact_time, rayleigh_time
    td.init(arch="cpu", precision=args.precision, cpu_threads=1, log_level="error")
    rng = np.random.default_rng(12345)
    X, V, kind, pairs, lo, hi = impact_layout(args.scale, rng)
    steel = td.Material("steel", density=RHO, youngs_modulus=E_IMP, poisson_ratio=NU, restitution=E_REST,
                        friction=MU)
    wmat = steel.replace(name="steel_wall")
    t_r = rayleigh_time(R_IMP, RHO, steel.shear_modulus, NU)
    A, B = kind == 0, kind == 1
    pi = np.array([p[0] for p in pairs]); pj = np.array([p[1] for p in pairs])
    a_idx = np.nonzero(A | B)[0]
    vt0 = V0 * math.tan(THETA_OBL)
    out = []
    skin = args.skin
    sc = _impact_scene(td, lo, hi, X, V, steel, wmat)
    c0 = time.process_time()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        # the sweep measures the error past the critical step on purpose: the dt guard only warns
        sim = td.Simulation(sc, td.models.hertz_mindlin(), dt=args.dt_fractions[0] * t_r, skin=skin * R_IMP,
                            guards={"dt": "warn"})
    build_cpu = time.process_time() - c0
    refs = _impact_refs(sim, td)
    m = 4 / 3 * math.pi * R_IMP ** 3 * RHO
    cap = hertz_contact_time(m / 2, R_IMP / 2, sc.pair_properties()[0][0]["effective_modulus"], V0) / 10
    t_end = GAP_MAX * R_IMP / V0 + 1.6 * max(refs["wall"]["t_c_elastic"], refs["pair"]["t_c_elastic"])
    st0 = sim.state_dict()
    rb0 = st0["scalars"]["n_rebuilds"]
    warm = True
    for dtf in args.dt_fractions:
        dt = dtf * t_r
        n_steps = int(math.ceil(t_end / dt))
        if warm:                                  # compile every kernel of a full run (not timed)
            _set_dt(sim, st0, dt)
            sim.run(steps=n_steps)
            warm = False
        cpu, wall, finals = [], [], []
        while len(cpu) < args.reps or (sum(cpu) < args.min_cpu and len(cpu) < args.max_reps):
            _set_dt(sim, st0, dt)
            cs, ws = time.process_time(), time.perf_counter()
            sim.run(steps=n_steps)
            cpu.append(time.process_time() - cs); wall.append(time.perf_counter() - ws)
            rb = sim.n_rebuilds - rb0
            if len(finals) < 2:
                s = sim.snapshot()
                finals.append((s["velocity"].copy(), s["angular_velocity"].copy()))
        bitwise = all(np.array_equal(finals[0][0], f[0]) for f in finals[1:])
        v, w = finals[0]
        e_all = np.concatenate([v[A, 2], v[B, 2], v[pj, 0] - v[pi, 0]]) / V0
        imp = (1 + refs["e_ode"]) * V0
        et = v[B, 0] / vt0
        et_ref = 1 - MU * imp / vt0
        w_ref = 2.5 * MU * imp / R_IMP
        res = {"dt_fraction": dtf, "precision": args.precision, "skin": skin, "dt": dt, "rayleigh_time": t_r,
               "source": _source_hash(),
               "auto_cap_dt": cap, "auto_dt": min(dtf * t_r, cap), "n_particles": int(len(X)),
               "n_impacts": int(len(e_all)), "steps": n_steps, "build_cpu_s": build_cpu,
               "steps_per_contact_pair": refs["pair"]["t_c"] / dt, "steps_per_contact_wall": refs["wall"]["t_c"] / dt,
               "cpu_s": float(np.median(cpu)), "cpu_s_min": min(cpu), "n_reps": len(cpu), "cpu_s_total": sum(cpu),
               "wall_s": float(np.median(wall)), "load": os.getloadavg(), "rebuilds": int(rb),
               "repeats_bitwise": bool(bitwise), "refs": refs,
               "e_err_mean": float(np.mean(np.abs(e_all / refs["e_ode"] - 1))),
               "e_err_max": float(np.max(np.abs(e_all / refs["e_ode"] - 1))),
               "e_bias": float(np.mean(e_all / refs["e_ode"] - 1)),
               "e_wall_head_on": float(v[A, 2].mean() / V0), "e_wall_oblique": float(v[B, 2].mean() / V0),
               "e_pair": float(((v[pj, 0] - v[pi, 0]) / V0).mean()),
               "et_err_mean": float(np.mean(np.abs(et / et_ref - 1))),
               "spin_err_mean": float(np.mean(np.abs(w[B, 1] / w_ref - 1))),
               "v_final_hash": float(np.sum(np.abs(v))) + float(np.sum(np.abs(w))) * 1e-6}
        if args.record:
            # δ(t) of every impact: untimed rerun from t = 0 (same arithmetic, same trajectory)
            _set_dt(sim, st0, dt)
            ts, ds = [], []

            def op(sm):
                sn = sm.snapshot()
                x = sn["position"]
                dw = R_IMP - (x[a_idx, 2] - Z_PLANE)
                dp = 2 * R_IMP - np.linalg.norm(x[pj] - x[pi], axis=1)
                ts.append(sn["time"]); ds.append(np.concatenate([dw, dp]))
            op(sim)
            sim.add_operation(op, td.Every(steps=1))
            sim.run(steps=n_steps)
            sim.operations.clear()
            dm, tcm = _contact_measure(np.array(ts), np.array(ds))
            nw = len(a_idx)
            derr = np.concatenate([dm[:nw] / refs["wall"]["delta_max"] - 1, dm[nw:] / refs["pair"]["delta_max"] - 1])
            terr = np.concatenate([tcm[:nw] / refs["wall"]["t_c"] - 1, tcm[nw:] / refs["pair"]["t_c"] - 1])
            res.update({"dmax_err_mean": float(np.nanmean(np.abs(derr))), "dmax_err_max": float(np.nanmax(np.abs(derr))),
                        "tc_err_mean": float(np.nanmean(np.abs(terr))), "tc_err_max": float(np.nanmax(np.abs(terr))),
                        "tc_bias": float(np.nanmean(terr)), "dmax_bias": float(np.nanmean(derr)),
                        "incomplete": int(np.isnan(terr).sum())})
        out.append(res)
        print(f"[impact {args.precision} dt={dtf} skin={skin}] cpu {res['cpu_s']:.4f} s x{len(cpu)}  rebuilds {rb}  "
              f"e_err {res['e_err_mean']:.2e}  dmax_err {res.get('dmax_err_mean', float('nan')):.2e}  "
              f"tc_err {res.get('tc_err_mean', float('nan')):.2e}  et_err {res['et_err_mean']:.2e}", flush=True)
    if args.check_fresh:
        # the dt swap is exact: a freshly built Simulation at the last dt gives bit-identical velocities
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            sim2 = td.Simulation(_impact_scene(td, lo, hi, X, V, steel, wmat), td.models.hertz_mindlin(),
                                 dt=args.dt_fractions[-1] * t_r, skin=skin * R_IMP, guards={"dt": "warn"})
        sim2.run(steps=out[-1]["steps"])
        vf = sim2.snapshot()["velocity"]
        _set_dt(sim, st0, args.dt_fractions[-1] * t_r)
        sim.run(steps=out[-1]["steps"])
        same = bool(np.array_equal(vf, sim.snapshot()["velocity"]))
        for r in out:
            r["fresh_build_bitwise_check"] = same
        print(f"[impact {args.precision} skin={skin}] fresh Simulation bit-identical to the dt-swapped one: {same}")
    with open(args.out, "w") as fh:
        json.dump(out, fh, indent=1)


# ================================================================================== spreading worker
def spreading_worker(args):
    import taichidem as td
    from taichidem.models import RollingEPSD, hertz_mindlin
    from taichidem.spreading import demo_study
    td.init(arch="cpu", precision=args.precision, cpu_threads=1, log_level="error")
    st = demo_study(smoke=True) if not args.tiny else _tiny_study()
    if args.perturb >= 0:
        # one heap particle moved by 1e-12 m along x (the chaos noise floor)
        k = args.perturb % len(st.scene._pos[0])
        st.scene._pos[0][k, 0] += 1e-12
    r_min = float(st.scene.particle_arrays()["radius"].min())
    sim_kw = dict(dt_fraction=args.dt_fraction, skin=args.skin * r_min)
    model = hertz_mindlin(rolling=RollingEPSD())
    sim = st.build(model, **sim_kw)
    sleep_op = None
    if args.sleep:
        # sleeping particles (taichidem.Sleep) with SpreadingStudy.attach_sleep's
        # defaults: at rest below 1 % of the blade speed for 3 checks, a check every 100 steps, nothing
        # sleeps within 4 d_max of the blade or a heap length + 2 d_max ahead of it
        sleep_op = st.attach_sleep(True)
    n0 = sim.n_particles
    sim.run(steps=1)                              # compile (not timed)
    la0 = os.getloadavg()
    c0, w0 = time.process_time(), time.perf_counter()
    res = st.run(settle_time=args.settle_time)
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    m = res.metrics
    out = {"dt_fraction": args.dt_fraction, "precision": args.precision, "skin": args.skin, "perturb": args.perturb,
           "sleep": bool(args.sleep), "dt": sim.dt, "dt_info": sim.dt_info, "r_min": r_min, "n_particles": n0,
           "steps": int(res.steps), "cpu_s": cpu, "wall_s": wall, "load_start": la0, "load_end": os.getloadavg(),
           "rebuilds": int(sim.n_rebuilds), "source": _source_hash(),
           "sleep_history_tail": (sleep_op.history[-1] if sleep_op is not None and sleep_op.history else None),
           "sleep_params": ({k: getattr(sleep_op, k) for k in ("speed", "checks", "wake_speed", "window", "lookahead")}
                            if sleep_op is not None else None),
           "sleep_max_asleep": (int(max(h[2] for h in sleep_op.history)) if sleep_op is not None and sleep_op.history
                                else None),
           "metrics": {k: (float(v) if isinstance(v, (int, float)) else v)
                                                        for k, v in m.items()}}
    out["process_cpu_s"] = time.process_time()         # the whole worker process: import, compile, run
    print(f"[spreading {args.precision} dt={args.dt_fraction} skin={args.skin} perturb={args.perturb}] "
          f"cpu {cpu:.1f} s  steps {res.steps}  phi {m['phi_mean']:.4f}  Rq {m['Rq']:.3e}", flush=True)
    with open(args.out, "w") as fh:
        json.dump(out, fh, indent=1)


def _tiny_study():
    """--quick: a much smaller blade scene (about 100 spheres, 0.5 mm plate) so that the mode runs fast."""
    from taichidem.psd import TruncatedNormal
    from taichidem.spreading import blade_study
    import taichidem as td
    steel = td.Material("316L", density=7980.0, youngs_modulus=2.1e8, poisson_ratio=0.3, restitution=0.5,
                        friction=0.5, rolling_friction=0.05)
    return blade_study(material=steel, psd=TruncatedNormal(60e-6, 8e-6, 45e-6, 80e-6), gap=150e-6,
                       blade_speed=0.4, plate_length=0.5e-3, width=0.3e-3, heap_length=0.3e-3, heap_height=0.3e-3,
                       step_height=60e-6)


# ================================================================================== runner
def _run_jobs(jobs, n_parallel):
    """jobs: list of (cache path, argv). Runs those without a cached result, n_parallel at a time. A
    ``.lock`` file claims a job, so two runners can share one queue."""
    todo = list(jobs)
    running = []
    t0 = time.time()
    while todo or running:
        while todo and len(running) < n_parallel:
            p, a = todo.pop(0)
            if os.path.exists(p):
                continue
            try:
                os.close(os.open(p + ".lock", os.O_CREAT | os.O_EXCL | os.O_WRONLY))
            except FileExistsError:
                continue
            tmp = p + ".tmp"
            log = open(p + ".log", "w")
            pr = subprocess.Popen([sys.executable, os.path.abspath(__file__)] + a + ["--out", tmp],
                                  stdout=log, stderr=subprocess.STDOUT)
            running.append((pr, p, tmp, log))
        time.sleep(0.5)
        for item in list(running):
            pr, p, tmp, log = item
            if pr.poll() is not None:
                log.close()
                running.remove(item)
                if pr.returncode == 0 and os.path.exists(tmp):
                    os.replace(tmp, p)
                    with open(p + ".log") as fh:
                        sys.stdout.write(fh.read())
                else:
                    print(f"FAILED ({pr.returncode}): {p}; see {p}.log", flush=True)
                os.remove(p + ".lock")
    return time.time() - t0


def _sleep_available():
    try:
        import taichidem as td
        return hasattr(td, "Sleep")
    except Exception:
        return False


def impact_jobs(cache, quick):
    if quick:
        dts, skins, precs, scale = (0.1, 0.2, 0.4), (0.3,), ("f64",), 0.1
    else:
        dts, skins, precs, scale = IMPACT_DT, IMPACT_SKIN, ("f64", "f32"), 1.0
    jobs = []
    for prec in precs:
        for skin in skins:
            p = os.path.join(cache, f"impact_{prec}_skin{skin}.json")
            a = ["--worker", "impact", "--precision", prec, "--dt-fractions", *[str(d) for d in dts],
                 "--skin", str(skin), "--scale", str(scale)]
            if skin == 0.3:
                a += ["--record"] + ([] if quick else ["--check-fresh"])
            jobs.append((p, a))
    return jobs


def spreading_jobs(cache, quick, sleep_ok):
    if quick:
        confs = [dict(dt=0.4, prec="f64", skin=0.3)]
        ref, reps, extra = dict(dt=0.2, prec="f64", skin=0.3), (1,), []
        tiny, settle = True, 0.004
    else:
        confs = spreading_configs()
        ref, reps, tiny, settle = SPREAD_REF, (17, 101, 203, 301), False, 0.02
        # the floor at the default resolution too, and ensembles (5 realisations) at dt_fraction 0.2 and 0.4
        extra = [dict(DEFAULT, perturb=k) for k in (17, 101)]
        if sleep_ok:
            extra += [dict(DEFAULT, sleep=True), dict(dt=0.4, prec="f64", skin=0.3, sleep=True)]
        extra += [dict(DEFAULT, perturb=k) for k in (203, 301)]
        extra += [dict(dt=0.4, prec="f64", skin=0.3, perturb=k) for k in (17, 101, 203, 301)]
    jobs = []
    allc = [dict(ref, perturb=-1)] + [dict(ref, perturb=k) for k in reps] + [dict(c, perturb=-1) for c in confs] + extra
    for c in allc:
        c.setdefault("perturb", -1)
        key = f"spread_{c['prec']}_dt{c['dt']}_skin{c['skin']}_p{c['perturb']}" + ("_sleep" if c.get("sleep") else "")
        a = ["--worker", "spreading", "--precision", c["prec"], "--dt-fraction", str(c["dt"]), "--skin", str(c["skin"]),
             "--perturb", str(c["perturb"]), "--settle-time", str(settle)] + (["--tiny"] if tiny else []) \
            + (["--sleep"] if c.get("sleep") else [])
        jobs.append((os.path.join(cache, key + ".json"), a))
    return jobs, ref


# ================================================================================== analysis
def pareto_front(points):
    """Indices of the non-dominated points of [(cost, error), ...] (smaller is better in both)."""
    idx = []
    for i, (c, e) in enumerate(points):
        dom = any((c2 <= c and e2 <= e) and (c2 < c or e2 < e) for j, (c2, e2) in enumerate(points) if j != i)
        if not dom:
            idx.append(i)
    return sorted(idx, key=lambda i: points[i][0])


def _is_default(r):
    return (abs(r["dt_fraction"] - DEFAULT["dt"]) < 1e-12 and r["precision"] == DEFAULT["prec"]
            and abs(r["skin"] - DEFAULT["skin"]) < 1e-12 and not r.get("sleep", False))


def analyse_impact(rows):
    # δ_max and t_c are measured once per (precision, dt) (skin 0.3); the trajectories do not depend on the
    # skin (checked: identical final velocities), so the others inherit them
    meas = {(r["precision"], r["dt_fraction"]): r for r in rows if "dmax_err_mean" in r}
    for r in rows:
        # cost = the smallest CPU time of the repeats (the machine is shared: contention only adds time)
        r.setdefault("cpu_s_median", r["cpu_s"])
        r["cpu_s"] = r["cpu_s_min"]
        m = meas.get((r["precision"], r["dt_fraction"]))
        r["same_trajectory_as_recorded"] = bool(m is not None and m["v_final_hash"] == r["v_final_hash"])
        for k in ("dmax_err_mean", "dmax_err_max", "tc_err_mean", "tc_err_max", "tc_bias", "dmax_bias"):
            if k not in r and m is not None:
                r[k] = m[k]
        r["err"] = max(r["e_err_mean"], r["dmax_err_mean"], r["tc_err_mean"])
        r["cpu_per_impact"] = r["cpu_s"] / r["n_impacts"]
    pts = [(r["cpu_s"], r["err"]) for r in rows]
    front = pareto_front(pts)
    for i, r in enumerate(rows):
        r["on_front"] = i in front
    fronts = {}
    for key in ("e_err_mean", "dmax_err_mean", "tc_err_mean", "et_err_mean"):
        fr = pareto_front([(r["cpu_s"], r[key]) for r in rows])
        fronts[key] = [(rows[i]["precision"], rows[i]["dt_fraction"], rows[i]["skin"]) for i in fr]
    return rows, front, fronts


def analyse_spreading(rows, ref):
    def match(r, c):
        return (abs(r["dt_fraction"] - c["dt"]) < 1e-12 and r["precision"] == c["prec"]
                and abs(r["skin"] - c["skin"]) < 1e-12 and not r.get("sleep", False))
    refset = [r for r in rows if match(r, ref)]
    phis = np.array([r["metrics"]["phi_mean"] for r in refset])
    rqs = np.array([r["metrics"]["Rq"] for r in refset])
    phi_ref, rq_ref = float(phis.mean()), float(rqs.mean())
    pd = [abs(a - b) for i, a in enumerate(phis) for b in phis[i + 1:]]
    rd = [abs(a - b) / rq_ref for i, a in enumerate(rqs) for b in rqs[i + 1:]]
    floor = {"phi": float(np.mean(pd)) if pd else float("nan"), "phi_max": float(np.max(pd)) if pd else float("nan"),
             "rq_rel": float(np.mean(rd)) if rd else float("nan"), "rq_rel_max": float(np.max(rd)) if rd else float("nan"),
             "n_ref_runs": len(refset), "phi_values": phis.tolist(), "rq_values": rqs.tolist(),
             "phi_ref": phi_ref, "rq_ref": rq_ref}
    # floor at the default resolution (mean pairwise difference within the default's realisations)
    dflt = [r for r in rows if match(r, DEFAULT)]
    if len(dflt) >= 2:
        dp = [x["metrics"]["phi_mean"] for x in dflt]; dr = [x["metrics"]["Rq"] for x in dflt]
        floor["phi_default"] = float(np.mean([abs(a - b) for i, a in enumerate(dp) for b in dp[i + 1:]]))
        floor["rq_rel_default"] = float(np.mean([abs(a - b) for i, a in enumerate(dr) for b in dr[i + 1:]])) / rq_ref
        floor["n_default_runs"] = len(dflt)
    for r in rows:
        r["is_ref_set"] = match(r, ref)
        r["dphi"] = abs(r["metrics"]["phi_mean"] - phi_ref)
        r["drq"] = abs(r["metrics"]["Rq"] - rq_ref) / rq_ref
        r["dphi_over_floor"] = r["dphi"] / floor["phi"] if floor["phi"] > 0 else float("inf")
        r["drq_over_floor"] = r["drq"] / floor["rq_rel"] if floor["rq_rel"] > 0 else float("inf")
        r["err"] = max(r["dphi_over_floor"], r["drq_over_floor"])       # in units of the noise floor
    # ensembles: settings run as several realisations (unperturbed + perturbed replicas)
    ens = {}
    for r in rows:
        if r.get("sleep"):
            continue
        ens.setdefault((r["precision"], r["dt_fraction"], r["skin"]), []).append(r)
    ensembles = []
    ref_e = ens.get((ref["prec"], ref["dt"], ref["skin"]), [])
    for key, rs in sorted(ens.items()):
        if len(rs) < 3:
            continue
        ph = np.array([x["metrics"]["phi_mean"] for x in rs]); rq = np.array([x["metrics"]["Rq"] for x in rs])
        cp = np.array([x["cpu_s"] for x in rs])
        e = {"config": key, "n": len(rs), "phi_mean": float(ph.mean()), "phi_sem": float(ph.std(ddof=1) / math.sqrt(len(ph))),
             "rq_mean": float(rq.mean()), "rq_sem": float(rq.std(ddof=1) / math.sqrt(len(rq))),
             "cpu_mean": float(cp.mean()), "cpu_std": float(cp.std(ddof=1))}
        if ref_e and rs is not ref_e:
            e["dphi_sigma"] = (e["phi_mean"] - floor["phi_ref"]) / math.hypot(e["phi_sem"], float(np.std(phis, ddof=1) / math.sqrt(len(phis))))
            e["drq_sigma"] = (e["rq_mean"] - floor["rq_ref"]) / math.hypot(e["rq_sem"], float(np.std(rqs, ddof=1) / math.sqrt(len(rqs))))
        ensembles.append(e)
    floor["ensembles"] = ensembles
    cand = [i for i, r in enumerate(rows) if r["perturb"] < 0 and not match(r, ref)]
    pts = [(rows[i]["cpu_s"], rows[i]["err"]) for i in cand]
    fr = [cand[k] for k in pareto_front(pts)]
    for i, r in enumerate(rows):
        r["on_front"] = i in fr
    # errors below the noise floor count as converged (clipped to 1 floor)
    frc = [cand[k] for k in pareto_front([(rows[i]["cpu_s"], max(rows[i]["err"], 1.0)) for i in cand])]
    for i, r in enumerate(rows):
        r["on_front_clipped"] = i in frc
    floor["front_clipped"] = [(rows[i]["precision"], rows[i]["dt_fraction"], rows[i]["skin"], rows[i].get("sleep", False))
                              for i in frc]
    return rows, floor, fr


def machine_info():
    info = {"platform": platform.platform(), "python": platform.python_version(), "cpus": os.cpu_count(),
            "load_at_report": os.getloadavg()}
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    info["cpu"] = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        import taichi
        info["taichi"] = ".".join(str(x) for x in taichi.__version__)
    except Exception:
        pass
    return info


def make_figure(imp, spr, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axs = plt.subplots(1, 2, figsize=(10.5, 3.6), dpi=90)
    mk = {"f64": "o", "f32": "s"}
    col = {0.1: "tab:blue", 0.15: "tab:blue", 0.3: "tab:orange", 0.6: "tab:green", 1.0: "tab:green"}
    if imp:
        ax = axs[0]
        for r in imp:
            ax.scatter(r["cpu_s"], r["err"], marker=mk[r["precision"]], c=col.get(r["skin"], "k"), s=22,
                       edgecolors="k" if r["on_front"] else "none", linewidths=0.8, zorder=3)
        fr = sorted([r for r in imp if r["on_front"]], key=lambda r: r["cpu_s"])
        ax.plot([r["cpu_s"] for r in fr], [r["err"] for r in fr], "k-", lw=0.8, zorder=2)
        for r in imp:
            if r["skin"] == 0.3 and r["precision"] == "f64":
                ax.annotate(f"{r['dt_fraction']:g}", (r["cpu_s"], r["err"]), fontsize=6, xytext=(3, 2),
                            textcoords="offset points")
        d = [r for r in imp if _is_default(r)]
        if d:
            ax.scatter(d[0]["cpu_s"], d[0]["err"], marker="*", s=160, facecolors="none", edgecolors="r", zorder=4,
                       label="default")
        ax.set_xscale("log"); ax.set_yscale("log")
        ax.set_xlabel("CPU s (timed run, 1 thread)")
        ax.set_ylabel("max(mean |Δe|/e, |Δδmax|, |Δtc|)")
        ax.set_title(f"impacts ({imp[0]['n_impacts']}); labels: dt_fraction", fontsize=8)
    if spr:
        ax = axs[1]
        for r in spr:
            if r["is_ref_set"]:
                ax.scatter(r["cpu_s"], max(r["err"], 1e-2), marker="x", c="gray", s=18, zorder=2)
                continue
            y = max(r["err"], 1e-2)
            ax.scatter(r["cpu_s"], y, marker=mk[r["precision"]], c=col.get(r["skin"], "k"), s=22,
                       edgecolors="k" if r["on_front"] else "none", linewidths=0.8, zorder=3)
            if r["skin"] == 0.3:
                ax.annotate(f"{r['dt_fraction']:g}" + ("p" if r["perturb"] >= 0 else "") + ("z" if r.get("sleep") else ""),
                            (r["cpu_s"], y), fontsize=6, xytext=(3, 2), textcoords="offset points")
        d = [r for r in spr if _is_default(r) and r["perturb"] < 0]
        if d:
            ax.scatter(d[0]["cpu_s"], max(d[0]["err"], 1e-2), marker="*", s=160, facecolors="none", edgecolors="r",
                       zorder=4)
        ax.axhline(1.0, color="gray", ls="--", lw=0.8)
        ax.set_xscale("log"); ax.set_yscale("log")
        ax.set_xlabel("CPU s (settle + stroke, 1 thread)")
        ax.set_ylabel("max(|Δφ̄|, |ΔRq|/Rq) / noise floor")
        ax.set_title("spreading (demo, smoke size)", fontsize=8)
    from matplotlib.lines import Line2D
    h = [Line2D([], [], marker="o", ls="", c="gray", label="f64"), Line2D([], [], marker="s", ls="", c="gray", label="f32"),
         Line2D([], [], marker="o", ls="", c="tab:blue", label="skin 0.1/0.15 r"),
         Line2D([], [], marker="o", ls="", c="tab:orange", label="skin 0.3 r"),
         Line2D([], [], marker="o", ls="", c="tab:green", label="skin 1.0/0.6 r"),
         Line2D([], [], marker="*", ls="", mfc="none", mec="r", ms=10, label="default"),
         Line2D([], [], marker="o", ls="", mfc="w", mec="k", label="on the front"),
         Line2D([], [], ls="--", c="gray", lw=0.8, label="noise floor (spreading)"),
         Line2D([], [], marker="x", ls="", c="gray", label="reference set (spreading)")]
    axs[1].legend(handles=h, fontsize=6, loc="upper left", bbox_to_anchor=(1.02, 1.0))
    from matplotlib.ticker import NullFormatter
    for ax in axs:
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.yaxis.set_minor_formatter(NullFormatter())
        ax.tick_params(labelsize=7)
        ax.xaxis.label.set_size(8); ax.yaxis.label.set_size(8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _fmt_cfg(c):
    return "/".join(str(x) for x in c)


def write_tables_md(path, imp, spr, summary, info, quick, ref):
    """The generated part of pareto.md (between the markers; the hand-written text around it is kept)."""
    L = ["<!-- generated by bench_pareto.py: begin -->", ""]
    L.append(f"Machine: {info.get('cpu', '?')}, {info['cpus']} cores (shared), {info['platform']}, Python "
             f"{info['python']}, Taichi {info.get('taichi', '?')}; all runs `cpu_threads=1`.")
    L.append("")
    if imp:
        n = imp[0]["n_impacts"]
        L += [f"### Impact test ({imp[0]['n_particles']} spheres, {n} impacts per run)", "",
              "CPU ms: smallest of the repeated timed runs (n_reps in the JSON; the median is there too); err = max(mean |Δe|/e, mean |Δδ_max|/δ_max, mean |Δt_c|/t_c) "
              "over all impacts; et: mean relative error of the tangential restitution of the oblique impacts. "
              "`*` on the Pareto front of (CPU s, err); load = 1-min load average at the end of the run.", "",
              "| prec | dt_fraction | skin/r_min | dt [ns] | steps/t_c (pair) | CPU ms | CPU µs/impact | rebuilds | \\|Δe\\|/e | \\|Δδ_max\\| | \\|Δt_c\\| | t_c bias | et err | err | front | load |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in sorted(imp, key=lambda r: (r["precision"] != "f64", r["skin"], r["dt_fraction"])):
            L.append(f"| {r['precision']} | {r['dt_fraction']:g} | {r['skin']:g} | {1e9 * r['dt']:.2f} | "
                     f"{r['steps_per_contact_pair']:.1f} | {1e3 * r['cpu_s']:.2f} | {1e6 * r['cpu_per_impact']:.1f} | "
                     f"{r['rebuilds']} | {r['e_err_mean']:.1e} | {r['dmax_err_mean']:.1e} | {r['tc_err_mean']:.1e} | "
                     f"{r['tc_bias']:+.1e} | {r['et_err_mean']:.1e} | {r['err']:.1e} | "
                     f"{'*' if r['on_front'] else ''}{' **default**' if _is_default(r) else ''} | {r['load'][0]:.1f} |")
        s = summary["impact"]
        L += ["", "Pareto front (CPU vs err), cheapest first: " + ", ".join(_fmt_cfg(c) for c in s["front"]) +
              " (precision/dt_fraction/skin).", "",
              f"Default (f64, 0.2, {DEFAULT['skin']:g} r) on the front: **{s['default_on_front']}**." +
              ("" if s["default_on_front"] else " Dominated by: " + "; ".join(
                  f"{_fmt_cfg(d[:3])} ({d[3]:.2f}× the CPU, {d[4]:.2f}× the error)" for d in s["dominating_default"])), ""]
        for k, v in s["fronts_per_error"].items():
            L.append(f"- front for {k}: " + ", ".join(_fmt_cfg(c) for c in v))
        L.append(f"- timed CPU of the impact sweep (all repeats): {s['total_cpu_timed_s']:.1f} s")
        L.append("")
    if spr:
        s = summary["spreading"]
        fl = s["noise_floor"]
        L += [f"### Spreading ({'a tiny blade scene (--quick)' if quick else 'demo_study(smoke=True)'}, "
              f"{spr[0]['n_particles']} spheres)", "",
              f"Reference set: dt_fraction {ref['dt']}, {ref['prec']}, skin {ref['skin']} r_min, {fl['n_ref_runs']} runs "
              f"(one unperturbed, the others with one heap particle moved by 1e-12 m): φ̄ = "
              + ", ".join(f"{x:.4f}" for x in fl["phi_values"]) + "; R_q = "
              + ", ".join(f"{1e6 * x:.2f}" for x in fl["rq_values"]) + " µm.", "",
              f"**Noise floor** (mean pairwise difference within the reference set): |Δφ̄| = {fl['phi']:.4f} "
              f"(max {fl['phi_max']:.4f}), |ΔR_q|/R_q = {fl['rq_rel']:.3f} (max {fl['rq_rel_max']:.3f})"
              + (f"; among the {fl['n_default_runs']} realisations at the default setting: |Δφ̄| = {fl['phi_default']:.4f}, "
                 f"|ΔR_q|/R_q = {fl['rq_rel_default']:.3f}" if "phi_default" in fl else "") + ".", "",
              "Errors are against the mean of the reference set; `/floor` = error / noise floor (below 1: not "
              "distinguishable from chaos, i.e. converged at this resolution). `p`: perturbed replica; `z`: sleeping on.", "",
              "| prec | dt_fraction | skin/r_min | run | dt [ns] | CPU s | steps | rebuilds | φ̄ | R_q [µm] | on plate | \\|Δφ̄\\| | \\|ΔR_q\\|/R_q | \\|Δφ̄\\|/floor | \\|ΔR_q\\|/floor | front | load |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in sorted(spr, key=lambda r: (r["precision"] != "f64", r["skin"], r["dt_fraction"], r["perturb"])):
            m = r["metrics"]
            tag = ("ref set" if r["is_ref_set"] else "") + (" p" if r["perturb"] >= 0 else "") + (" z" if r.get("sleep") else "")
            L.append(f"| {r['precision']} | {r['dt_fraction']:g} | {r['skin']:g} | {tag.strip()} | {1e9 * r['dt']:.1f} | "
                     f"{r['cpu_s']:.1f} | {r['steps']} | {r['rebuilds']} | {m['phi_mean']:.4f} | {1e6 * m['Rq']:.2f} | "
                     f"{int(m['n_on_plate'])} | "
                     f"{r['dphi']:.4f} | {r['drq']:.3f} | {r['dphi_over_floor']:.2f} | {r['drq_over_floor']:.2f} | "
                     f"{'*' if r['on_front'] else ''}{' **default**' if _is_default(r) and r['perturb'] < 0 else ''} | "
                     f"{r['load_end'][0]:.1f} |")
        if fl.get("ensembles"):
            L += ["", "Ensembles (settings run as several realisations: the unperturbed run and replicas with one "
                  "particle moved by 1e-12 m): mean ± standard error, and the difference from the reference "
                  "ensemble in units of the combined standard error (σ).", "",
                  "| prec/dt_fraction/skin | n | CPU s (mean ± sd) | φ̄ | R_q [µm] | Δφ̄ [σ] | ΔR_q [σ] |", "|---|---|---|---|---|---|---|"]
            for e in fl["ensembles"]:
                L.append(f"| {_fmt_cfg(e['config'])} | {e['n']} | {e['cpu_mean']:.1f} ± {e['cpu_std']:.1f} | "
                         f"{e['phi_mean']:.4f} ± {e['phi_sem']:.4f} | {1e6 * e['rq_mean']:.1f} ± {1e6 * e['rq_sem']:.1f} | "
                         + (f"{e['dphi_sigma']:+.2f} | {e['drq_sigma']:+.2f} |" if "dphi_sigma" in e else "(reference) | |"))
        L += ["", "Pareto front (CPU s vs max(|Δφ̄|/floor, |ΔR_q|/floor), reference set excluded), cheapest first: "
              + ", ".join(_fmt_cfg(c) for c in s["front"]) + " (precision/dt_fraction/skin/sleep).", "",
              f"Default on the front: **{s['default_on_front']}**."
              + ("" if s["default_on_front"] else " Dominated by: " + "; ".join(
                  f"{_fmt_cfg(d[:3])} ({d[3]:.2f}× the CPU, err {d[4]:.2f} vs {d[5]:.2f} floors)"
                  for d in s["dominating_default"])),
              "Front with every error below the noise floor counted as converged (err clipped to 1 floor): "
              + ", ".join(_fmt_cfg(c) for c in fl["front_clipped"]) + ".",
              f"Sleeping particles measured: {s['sleep_measured']}.",
              f"Timed CPU of the spreading sweep: {s['total_cpu_timed_s']:.0f} s.", ""]
    L.append("<!-- generated by bench_pareto.py: end -->")
    block = "\n".join(L)
    old = open(path).read() if os.path.exists(path) else "# Run time against error\n\n"
    a, b = "<!-- generated by bench_pareto.py: begin -->", "<!-- generated by bench_pareto.py: end -->"
    if a in old and b in old:
        new = old[:old.index(a)] + block + old[old.index(b) + len(b):]
    else:
        new = old.rstrip() + "\n\n" + block + "\n"
    with open(path, "w") as fh:
        fh.write(new)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--part", choices=("impact", "spreading", "report", "all"), default="all")
    ap.add_argument("--jobs", type=int, default=None, help="worker processes at a time (default 1; --quick: 2)")
    ap.add_argument("--force", action="store_true", help="ignore cached per-run results")
    ap.add_argument("--clear-locks", action="store_true", help="remove stale job locks of a killed runner")
    # worker options
    ap.add_argument("--worker", choices=("impact", "spreading"))
    ap.add_argument("--precision", default="f64")
    ap.add_argument("--dt-fractions", type=float, nargs="+")
    ap.add_argument("--dt-fraction", type=float)
    ap.add_argument("--skins", type=float, nargs="+")
    ap.add_argument("--skin", type=float, default=0.3)
    ap.add_argument("--scale", type=float, default=1.0)
    ap.add_argument("--reps", type=int, default=3, help="least number of timed repeats")
    ap.add_argument("--min-cpu", type=float, default=0.5, help="repeat until this much CPU [s] was timed")
    ap.add_argument("--max-reps", type=int, default=40)
    ap.add_argument("--record", action="store_true")
    ap.add_argument("--check-fresh", action="store_true")
    ap.add_argument("--perturb", type=int, default=-1)
    ap.add_argument("--settle-time", type=float, default=0.02)
    ap.add_argument("--tiny", action="store_true")
    ap.add_argument("--sleep", action="store_true")
    ap.add_argument("--out")
    args = ap.parse_args()
    if args.worker == "impact":
        return impact_worker(args)
    if args.worker == "spreading":
        return spreading_worker(args)

    if args.jobs is None:
        args.jobs = 2 if args.quick else 1
    cache = os.path.join(HERE, "cache", "pareto_quick" if args.quick else "pareto")
    os.makedirs(cache, exist_ok=True)
    if args.force:
        for f in os.listdir(cache):
            os.remove(os.path.join(cache, f))
    if args.clear_locks:
        for f in os.listdir(cache):
            if f.endswith(".lock"):
                os.remove(os.path.join(cache, f))
    outdir = cache if args.quick else RESULTS
    c0 = time.time()
    sleep_ok = _sleep_available()
    ij = impact_jobs(cache, args.quick)
    sj, ref = spreading_jobs(cache, args.quick, sleep_ok)
    if args.part in ("impact", "all"):
        _run_jobs(ij, args.jobs)
    if args.part in ("spreading", "all"):
        _run_jobs(sj, args.jobs)
    # ---- collect
    imp = []
    for p, _ in ij:
        if os.path.exists(p):
            with open(p) as fh:
                imp.extend(json.load(fh))
    spr = []
    for p, _ in sj:
        if os.path.exists(p):
            with open(p) as fh:
                spr.append(json.load(fh))
    info = machine_info()
    summary = {}
    if imp:
        imp, front, fronts = analyse_impact(imp)
        d = [r for r in imp if _is_default(r)]
        dom = []
        if d:
            dd = d[0]
            dom = [(r["precision"], r["dt_fraction"], r["skin"], r["cpu_s"] / dd["cpu_s"], r["err"] / dd["err"])
                   for r in imp if r["cpu_s"] <= dd["cpu_s"] and r["err"] <= dd["err"] and r is not dd]
        summary["impact"] = {"front": [(imp[i]["precision"], imp[i]["dt_fraction"], imp[i]["skin"]) for i in front],
                             "fronts_per_error": fronts, "default_on_front": bool(d and d[0]["on_front"]),
                             "dominating_default": dom,
                             "total_cpu_timed_s": sum(r["cpu_s_total"] for r in imp)}
        with open(os.path.join(outdir, "pareto_impact.json"), "w") as fh:
            json.dump({"machine": info, "summary": summary["impact"], "runs": imp}, fh, indent=1)
    if spr:
        spr, floor, sfront = analyse_spreading(spr, ref)
        d = [r for r in spr if _is_default(r) and r["perturb"] < 0]
        dom = []
        if d:
            dd = d[0]
            dom = [(r["precision"], r["dt_fraction"], r["skin"], r["cpu_s"] / dd["cpu_s"], r["err"], dd["err"])
                   for r in spr if r["perturb"] < 0 and not r["is_ref_set"] and r is not dd
                   and r["cpu_s"] <= dd["cpu_s"] and r["err"] <= dd["err"]]
        summary["spreading"] = {"noise_floor": floor, "front": [(spr[i]["precision"], spr[i]["dt_fraction"], spr[i]["skin"],
                                                                   spr[i].get("sleep", False)) for i in sfront],
                                "default_on_front": bool(d and d[0]["on_front"]), "dominating_default": dom,
                                "sleep_measured": any(r.get("sleep") for r in spr),
                                "total_cpu_timed_s": sum(r["cpu_s"] for r in spr)}
        with open(os.path.join(outdir, "pareto_spreading.json"), "w") as fh:
            json.dump({"machine": info, "summary": summary["spreading"], "runs": spr}, fh, indent=1)
    if imp or spr:
        make_figure(imp, spr, os.path.join(outdir, "pareto.png"))
        write_tables_md(os.path.join(outdir, "pareto.md"), imp, spr, summary, info, args.quick, ref)
    # ---- print tables
    if imp:
        print("\nIMPACT  prec dt_frac skin  steps/tc(pair)  CPU s   CPU µs/impact  rebuilds  |de|/e    |ddmax|   |dtc|    "
              "et_err  front")
        for r in sorted(imp, key=lambda r: (r["precision"], r["skin"], r["dt_fraction"])):
            print(f"        {r['precision']}  {r['dt_fraction']:<5g}  {r['skin']:<4g}  {r['steps_per_contact_pair']:8.1f}  "
                  f"{r['cpu_s']:8.3f}  {1e6 * r['cpu_per_impact']:10.1f}  {r['rebuilds']:6d}  {r['e_err_mean']:.2e}  "
                  f"{r['dmax_err_mean']:.2e}  {r['tc_err_mean']:.2e}  {r['et_err_mean']:.2e}  "
                  f"{'*' if r['on_front'] else ''}{' DEFAULT' if _is_default(r) else ''}")
        print("impact summary:", json.dumps(summary["impact"], default=str))
    if spr:
        print("\nSPREADING  prec dt_frac skin perturb  CPU s  steps  rebuilds  phi    Rq[um]   |dphi|  |dRq|/Rq  "
              "/floor(phi, Rq)  front")
        for r in sorted(spr, key=lambda r: (r["precision"], r["skin"], r["dt_fraction"], r["perturb"])):
            m = r["metrics"]
            print(f"           {r['precision']}  {r['dt_fraction']:<5g} {r['skin']:<4g} {r['perturb']:4d}{'z' if r.get('sleep') else ' '} "
                  f"{r['cpu_s']:7.1f} {r['steps']:7d} {r['rebuilds']:6d}  {m['phi_mean']:.4f} {1e6 * m['Rq']:7.2f}  "
                  f"{r['dphi']:.4f}  {r['drq']:.3f}  {r['dphi_over_floor']:5.2f} {r['drq_over_floor']:5.2f}  "
                  f"{'*' if r['on_front'] else ''}{' DEFAULT' if _is_default(r) and r['perturb'] < 0 else ''}")
        print("spreading summary:", json.dumps(summary["spreading"], default=str))
    print(f"\nrunner wall time {time.time() - c0:.0f} s; results in {outdir}")


if __name__ == "__main__":
    main()
