"""Conformance matrix: every contact reads its own pair's properties, on every wall kind, with and without
``set_pair``, on both list layouts and every step driver.

What it covers, in one scene per case (property family, layout, driver: the covering ``CASES`` below):

* pair properties, each read by the term that needs it: E* (``NormalHertz``, ``NormalDMT``), G*
  (``TangentialMindlin``'s stiffness, ``TwistingSDS``), e (``DampingRestitution``, the Mindlin dashpot), μ
  (the Coulomb limit), μ_r (``RollingConstantTorque`` on the full list, ``RollingEPSD`` on the half
  list), μ_t (``TwistingSDS(limit="twisting_friction")``), k (``NormalHooke``), γ (``NormalDMT``) and the
  liquid properties γ_l, θ, V_b (``CohesionLiquidBridge``);
* contacts: particle–particle between two different materials, and particle–wall on a ``WallPlane``, a
  ``WallBox`` from inside and from outside, a capped ``WallCylinder`` (mantle and cap), an infinite
  ``WallCylinder`` and a ``WallMesh``; every wall has a material of its own (none of them material 0);
* pair rows set three ways: the mixing rules, ``Scene.set_pair`` before the run and
  ``Simulation.set_pair`` during it (a distinct particle material for each);
* layouts and drivers: the full list (serial block kernel, per-step kernels) and the half list (serial
  block kernel, per-step kernels, the threaded block kernel); on an accelerator (``TAICHIDEM_ARCH``) the
  device path of both layouts.

Each probe sphere is pressed into one contact with a prescribed overlap, normal and tangential velocity
and spin; after one step of dt = 1e-12 s its force and torque are compared with the closed-form
single-contact answer of the pair's properties (physics-notes §1–§6), written here from the formulas,
not from the code. Two probes per contact: a sticking one (small slip: Mindlin dashpot, G* and e) and a
sliding one (large slip, rolling and twisting spin: the μ, μ_r and μ_t limits).
"""
import math
import os

import numpy as np
import pytest

import taichidem as td
from taichidem import runtime
from taichidem.engine import EngineOptions
from taichidem.geometry import WallBox, WallCylinder, WallMesh, WallPlane
from taichidem.models import (ContactModel, DampingRestitution, NormalDMT, NormalHertz, NormalHooke,
                              RollingConstantTorque, RollingEPSD, TangentialMindlin, TwistingSDS)
from taichidem.models.liquid_bridge import CohesionLiquidBridge

MM = 1e-3
R = 0.1 * MM            # probe radius [m]
DELTA = 1e-6            # prescribed overlap [m]
DT = 1e-12              # [s]: the state moves by < 1e-10 relative during the step (see _TOL)
VN = 0.5                # approach speed [m/s]
VT_STICK, VT_SLIDE = 0.02, 50.0      # slip speeds [m/s] below / far above the Coulomb limit
W_SLIDE = 1e6           # spin [rad/s] of the sliding probe, in rolling and twisting (both limits reached)
# relative tolerance on force and torque: the reference is exact for the state at the start of the step
# but for what moves during one step of 1e-12 s (the overlap by 5e-13 m: 7.5e-7 relative in the Hertz
# force; the spring by v_t dt: below 1e-6 of the dashpot); a pair row mixed up changes the answer by
# 10 % or more (the materials below differ by factors of 1.3 to 5)
_TOL = 2e-5

ARCH = runtime.arch_name()
CPU = ARCH == "cpu"


def _mat(name, E, nu, e, mu, mur, mut, k, gam, gl, th, vb, rho=2500.0):
    return td.Material(name, density=rho, youngs_modulus=E, poisson_ratio=nu, restitution=e, friction=mu,
                       rolling_friction=mur, twisting_friction=mut, stiffness=k, surface_energy=gam,
                       surface_tension=gl, contact_angle=th, liquid_volume=vb)


# walls and wall materials (each wall its own)
WALL_MATS = {
    "plane": _mat("w_plane", 5e8, 0.20, 0.40, 0.60, 0.050, 0.30, 900.0, 0.080, 0.050, 0.2, 2e-14),
    "box_in": _mat("w_box_in", math.inf, 0.30, 0.55, 0.45, 0.080, 0.20, 1500.0, 0.120, 0.060, 0.4, 4e-14),
    "box_out": _mat("w_box_out", 2e8, 0.25, 0.35, 0.70, 0.120, 0.45, 600.0, 0.060, 0.070, 0.1, 1e-14),
    "cyl_capped": _mat("w_cyl_capped", 8e8, 0.35, 0.65, 0.35, 0.030, 0.15, 1200.0, 0.160, 0.040, 0.6, 5e-14),
    "cyl_inf": _mat("w_cyl_inf", 3e8, 0.28, 0.45, 0.55, 0.090, 0.35, 700.0, 0.100, 0.080, 0.3, 3e-14),
    "mesh": _mat("w_mesh", 6e8, 0.22, 0.30, 0.40, 0.060, 0.25, 1100.0, 0.140, 0.055, 0.5, 6e-14),
}
# particle materials: P_* probe the walls and pair with Q_*; one per way of setting the pair row
P_MATS = {v: _mat(f"p_{v}", E, nu, e, mu, mur, mut, k, g, gl, th, vb) for v, (E, nu, e, mu, mur, mut, k, g, gl, th, vb)
          in {"mix": (1e8, 0.30, 0.90, 0.30, 0.020, 0.10, 400.0, 0.040, 0.030, 0.1, 1e-14),
              "scene": (1.3e8, 0.26, 0.80, 0.25, 0.040, 0.12, 500.0, 0.048, 0.035, 0.15, 1.5e-14),
              "run": (0.8e8, 0.33, 0.70, 0.20, 0.030, 0.08, 350.0, 0.032, 0.045, 0.25, 2.5e-14)}.items()}
Q_MATS = {v: _mat(f"q_{v}", E, nu, e, mu, mur, mut, k, g, gl, th, vb) for v, (E, nu, e, mu, mur, mut, k, g, gl, th, vb)
          in {"mix": (2.5e8, 0.21, 0.60, 0.50, 0.070, 0.40, 800.0, 0.120, 0.065, 0.35, 3e-14),
              "scene": (1.8e8, 0.31, 0.50, 0.65, 0.100, 0.30, 650.0, 0.100, 0.025, 0.45, 4e-14),
              "run": (3.5e8, 0.24, 0.75, 0.40, 0.050, 0.22, 950.0, 0.072, 0.075, 0.05, 2e-14)}.items()}

FAMILIES = {
    # property family: the pair properties it overrides, and (model on the full list, on the half list)
    "hertz": ("effective_modulus", "effective_shear_modulus", "restitution", "friction", "rolling_friction",
              "twisting_friction"),
    "hooke": ("stiffness", "restitution"),
    "cohesive": ("effective_modulus", "restitution", "surface_energy", "surface_tension", "contact_angle",
                 "liquid_volume"),
}


def _model(family, half):
    if family == "hertz":
        return ContactModel(normal=NormalHertz(), damping=DampingRestitution(clip=False),
                            tangential=TangentialMindlin(),
                            rolling=RollingEPSD() if half else RollingConstantTorque(),
                            twisting=TwistingSDS(limit="twisting_friction"))
    if family == "hooke":
        return ContactModel(normal=NormalHooke(), damping=DampingRestitution(clip=False))
    return ContactModel(normal=NormalDMT(), damping=DampingRestitution(clip=False),
                        cohesion=CohesionLiquidBridge())


# ---------------------------------------------------------------- reference pair properties (§1, §6)
def _mixed(a, b):
    def inv(m):
        return 0.0 if math.isinf(m.youngs_modulus) else (1 - m.poisson_ratio ** 2) / m.youngs_modulus

    def inv_g(m):
        if math.isinf(m.youngs_modulus):
            return 0.0
        return (2 - m.poisson_ratio) / (m.youngs_modulus / (2 * (1 + m.poisson_ratio)))
    g = lambda x, y: math.sqrt(x * y)  # noqa: E731
    return {"effective_modulus": 1 / (inv(a) + inv(b)), "effective_shear_modulus": 1 / (inv_g(a) + inv_g(b)),
            "restitution": g(a.restitution, b.restitution), "friction": g(a.friction, b.friction),
            "rolling_friction": g(a.rolling_friction, b.rolling_friction),
            "twisting_friction": g(a.twisting_friction, b.twisting_friction),
            "stiffness": 2 * a.stiffness * b.stiffness / (a.stiffness + b.stiffness),
            "surface_energy": g(a.surface_energy, b.surface_energy),
            "surface_tension": 0.5 * (a.surface_tension + b.surface_tension),
            "contact_angle": 0.5 * (a.contact_angle + b.contact_angle),
            "liquid_volume": 0.5 * (a.liquid_volume + b.liquid_volume)}


def _override(family, k):
    """Distinct override values for contact number ``k`` (a wall, or the particle pair)."""
    f = 1.0 + 0.17 * (k + 1)
    vals = {"effective_modulus": 0.7e8 * f, "effective_shear_modulus": 0.45e8 / f, "restitution": 0.2 + 0.05 * k,
            "friction": 0.15 + 0.04 * k, "rolling_friction": 0.01 + 0.013 * k, "twisting_friction": 0.05 + 0.04 * k,
            "stiffness": 300.0 * f, "surface_energy": 0.02 * f, "surface_tension": 0.02 * f,
            "contact_angle": 0.05 + 0.07 * k,
            # the run-time rows (k >= 7) reuse the scene rows' volumes, shuffled: a larger volume would
            # extend the compiled interaction range (Simulation.set_pair refuses that)
            "liquid_volume": 1e-14 * (1 + 0.1 * ((k + 3 * (k // 7)) % 7))}
    return {p: vals[p] for p in FAMILIES[family]}


def _beta(e):
    return math.log(e) / math.sqrt(math.log(e) ** 2 + math.pi ** 2)


def _law(family, half, pp, n, delta, vi, wi, vj, wj, ri, rj, Ii, hist):
    """One evaluation of the contact law (physics-notes §1-§6, EDEM forms; ``rj`` None: a wall at rest):
    the force [N] and torque [N m] on sphere i, and the new history (tangential spring [m], rolling
    spring [N m], twist angle [rad]) from ``hist``, for overlap ``delta`` [m] and normal ``n`` (to i)."""
    wall = rj is None
    mi = Ii / (0.4 * ri * ri)
    mj = None if wall else Ij_of(rj) / (0.4 * rj * rj)
    Rs = ri if wall else ri * rj / (ri + rj)
    ms = mi if wall else mi * mj / (mi + mj)
    vrel = vi - vj - np.cross(ri * wi + (0.0 if wall else rj) * wj, n)
    vn = vrel @ n
    vt = vrel - vn * n
    wrel = wi - wj
    zero = np.zeros(3)
    if family == "hooke":
        k = pp["stiffness"]
        fn = k * delta - 2 * (-_beta(pp["restitution"])) * math.sqrt(k * ms) * vn
        return fn * n, zero, hist
    E = pp["effective_modulus"]
    a = math.sqrt(Rs * delta)
    Sn = 2 * E * a
    C = 2 * math.sqrt(5 / 6) * (-_beta(pp["restitution"]))
    fn = 4 / 3 * E * a * delta - C * math.sqrt(Sn * ms) * vn
    if family == "cohesive":
        fn -= 4 * math.pi * pp["surface_energy"] * Rs           # DMT (touching)
        Rb = Rs if wall else 2 * Rs
        V = pp["liquid_volume"] / Rb ** 3
        th = pp["contact_angle"]
        if wall:   # Mikami's sphere-plane fit at zero gap (ln V coefficient -0.012, see models.liquid)
            B = (-0.016 * math.log(V) - 0.76) * th ** 2 - 0.012 * math.log(V) + 1.2
            Cb = 0.013 * math.log(V) + 0.18
        else:
            B = (-0.34 * math.log(V) - 0.96) * th ** 2 - 0.019 * math.log(V) + 0.48
            Cb = 0.0042 * math.log(V) + 0.078
        fn -= math.pi * Rb * pp["surface_tension"] * (math.exp(B) + Cb)
        return fn * n, zero, hist
    s_t, M_k, theta = hist
    # Mindlin: the spring (projected on the tangent plane, length kept) plus v_t dt, and the dashpot;
    # Coulomb limit on the total normal force, the spring then reset to hold the limit
    if s_t @ s_t > 0:
        l0 = np.linalg.norm(s_t)
        s_t = s_t - (s_t @ n) * n
        s_t *= l0 / np.linalg.norm(s_t)
    s_t = s_t + vt * DT
    St = 8 * pp["effective_shear_modulus"] * a
    Ct = 2 * math.sqrt(5 / 6) * (-_beta(pp["restitution"]))
    F_t = -St * s_t - Ct * math.sqrt(St * ms) * vt
    lim = pp["friction"] * abs(fn)
    if np.linalg.norm(F_t) > lim:
        F_t *= lim / np.linalg.norm(F_t)
        s_t = -F_t / St
    torque = np.cross(-ri * n, F_t)
    mur = pp["rolling_friction"]
    wr = wrel - (wrel @ n) * n
    if half:
        # EPSD (Ai et al. 2011): spring k_r = 2.25 k_n mu_r^2 R*^2 and dashpot, limit mu_r R* |F_n|
        kr = 2.25 * Sn * mur ** 2 * Rs ** 2
        if M_k @ M_k > 0:
            l0 = np.linalg.norm(M_k)
            M_k = M_k - (M_k @ n) * n
            M_k *= l0 / np.linalg.norm(M_k)
        M_k = M_k - kr * DT * wr
        limr = mur * Rs * abs(fn)
        if np.linalg.norm(M_k) > limr:
            M_k *= limr / np.linalg.norm(M_k)
            Mt = M_k
        else:
            Re = Rs if wall else 2 * Rs
            Mt = M_k - 2 * 0.3 * math.sqrt(1.4 * ms * Re ** 2 * kr) * wr
            if np.linalg.norm(Mt) > limr:
                Mt *= limr / np.linalg.norm(Mt)
        torque = torque + Mt
    elif np.linalg.norm(wr) > 0:
        # EDEM's constant directional torque mu_r |F_n| R_i, capped (anti-chatter) so that it removes at
        # most the share s of the relative rolling spin in one step: s I |w_r| / dt (s = 1/2 wall, 1/4 pair)
        share = 0.5 if wall else 0.25
        M = min(mur * abs(fn) * ri, share * Ii * np.linalg.norm(wr) / DT)
        torque = torque - M * wr / np.linalg.norm(wr)
    # twisting: spring 0.5 k_t a^2 on the twist angle, dashpot, slider mu_t a |F_n|
    W = wrel @ n
    theta = theta + W * DT
    ktw = 0.5 * St * a * a
    Re = Rs if wall else 2 * Rs
    Mtw = -ktw * theta - 2 * 0.3 * math.sqrt(ktw * 0.4 * ms * Re ** 2) * W
    limt = pp["twisting_friction"] * a * abs(fn)
    if abs(Mtw) > limt:
        Mtw = math.copysign(limt, Mtw)
        theta = -Mtw / ktw
    return fn * n + F_t, torque + Mtw * n, (s_t, M_k, theta)


def Ij_of(r):
    """Moment of inertia [kg m^2] of a probe sphere of radius ``r`` [m] (density 2500 kg/m^3)."""
    return 0.4 * (4 / 3 * math.pi * r ** 3 * 2500.0) * r * r


def _reference(family, half, pp0, pp, n, vi, wi, ri, vj=None, wj=None, rj=None):
    """Force [N] and torque [N m] on sphere i (and on j, for a particle pair) after the step: the forces
    at t = 0 (pair row ``pp0``: the one in force when the Simulation was built) set the predicted
    velocities and spins and the histories; the step evaluates with ``pp`` at the overlap moved by
    v_half dt. Sphere j (``rj``) starts at rest; ``rj`` None: a wall at rest."""
    wall = rj is None
    h0 = (np.zeros(3), np.zeros(3), 0.0)
    Ii = Ij_of(ri)
    mi = Ii / (0.4 * ri * ri)
    if wall:
        F0, T0, hi = _law(family, half, pp0, n, DELTA, vi, wi, np.zeros(3), np.zeros(3), ri, None, Ii, h0)
        vh = vi + 0.5 * DT * F0 / mi
        delta = DELTA - (vh @ n) * DT
        F1, T1, _ = _law(family, half, pp, n, delta, vi + DT * F0 / mi, wi + DT * T0 / Ii, np.zeros(3),
                         np.zeros(3), ri, None, Ii, hi)
        return (F1, T1), None
    Ij = Ij_of(rj)
    mj = Ij / (0.4 * rj * rj)
    F0, T0, hi = _law(family, half, pp0, n, DELTA, vi, wi, vj, wj, ri, rj, Ii, h0)
    F0j, T0j, hj = _law(family, half, pp0, -n, DELTA, vj, wj, vi, wi, rj, ri, Ij, h0)
    vhi, vhj = vi + 0.5 * DT * F0 / mi, vj + 0.5 * DT * F0j / mj
    delta = DELTA - ((vhi - vhj) @ n) * DT
    vpi, wpi = vi + DT * F0 / mi, wi + DT * T0 / Ii
    vpj, wpj = vj + DT * F0j / mj, wj + DT * T0j / Ij
    F1, T1, _ = _law(family, half, pp, n, delta, vpi, wpi, vpj, wpj, ri, rj, Ii, hi)
    F1j, T1j, _ = _law(family, half, pp, -n, delta, vpj, wpj, vpi, wpi, rj, ri, Ij, hj)
    return (F1, T1), (F1j, T1j)


# ---------------------------------------------------------------- the scene
def _walls():
    """(name, wall, material key, probe sites): each site a (contact point [m], unit normal into the
    sphere), the sites of one wall 0.5-1 mm apart and far from every other wall."""
    ez, ex, ey = np.array([0, 0, 1.0]), np.array([1.0, 0, 0]), np.array([0, 1.0, 0])
    sites = {}
    sites["plane"] = [(np.array([2.0 + k, 10.0, 0.0]) * MM, ez) for k in range(6)]
    sites["box_in"] = [(np.array([19.0, 4.0 + 2 * k, 10.0]) * MM, -ex) for k in range(6)]
    sites["box_out"] = [(np.array([2.3 + 0.7 * (k % 3), 2.4 + 1.2 * (k // 3), 6.0]) * MM, ez) for k in range(6)]
    cap = [(np.array([14.0 + dx, 12.0, 5.0 + dz]) * MM, ey) for dx in (-0.5, 0.0, 0.5) for dz in (-0.3, 0.3)]
    mantle = [(np.array([14.0, 8.75 + 0.5 * k, 6.0]) * MM, ez) for k in range(6)]
    sites["cyl_capped"] = cap + mantle
    sites["cyl_inf"] = [(np.array([8.0, 2.0 + 3 * k, 6.0]) * MM, ez) for k in range(6)]
    sites["mesh"] = [(np.array([x, y, 12.0]) * MM, ez) for x, y in ((3, 4), (4, 5), (3, 5), (5, 3), (4, 3), (5, 4))]
    quad = np.array([[2, 2, 12], [6, 2, 12], [6, 6, 12], [2, 6, 12]], float) * MM
    walls = [
        ("plane", WallPlane(origin=[0, 0, 0], normal=[0, 0, 1])),
        ("box_in", WallBox(lo=np.array([-5.0, -5.0, -5.0]) * MM, hi=np.array([19.0, 25.0, 25.0]) * MM, inside=True)),
        ("box_out", WallBox(lo=np.array([2.0, 2.0, 5.0]) * MM, hi=np.array([4.0, 4.0, 6.0]) * MM, inside=False)),
        ("cyl_capped", WallCylinder(center=np.array([14.0, 10.0, 5.0]) * MM, axis=[0, 1, 0], radius=1 * MM,
                                    length=4 * MM)),
        ("cyl_inf", WallCylinder(center=np.array([8.0, 0.0, 5.0]) * MM, axis=[0, 1, 0], radius=1 * MM,
                                 length=math.inf)),
        ("mesh", WallMesh(quad, [[0, 1, 2], [0, 2, 3]], name="mesh")),
    ]
    return [(name, w, sites[name]) for name, w in walls]


def _build(family, half):
    """The scene, the probes [(id, contact, variant, reference args)] and the run-time overrides."""
    sc = td.Scene(bounds=([0, 0, 0], [20 * MM, 20 * MM, 20 * MM]), gravity=(0, 0, 0))
    probes = []
    run_pairs = []
    walls = _walls()
    variants = ("mix", "scene", "run")
    pid = 0
    # particle pairs P_v (moving, spinning) against Q_v (at rest), along x at z = 16 mm; first, so that
    # material 0 is a partner material (q_mix) that no wall contact may read
    for k, v in enumerate(variants):
        for slide in (False, True):
            c = np.array([3.0 + 5 * k + (2.0 if slide else 0.0), 16.0, 16.0]) * MM
            n = np.array([-1.0, 0.0, 0.0])                # from Q (at +x) to P
            t1 = np.array([0.0, 0.6, 0.8])
            t2 = np.cross(n, t1)
            xi = c
            xj = c + (1.8 * R - DELTA) * np.array([1.0, 0, 0])
            vel = -VN * n + (VT_SLIDE if slide else VT_STICK) * t1
            w = W_SLIDE * (0.8 * t2 + 0.6 * n) if slide else np.zeros(3)
            sc.add_particles(positions=[xj], radii=0.8 * R, material=Q_MATS[v])
            sc.add_particles(positions=[xi], radii=R, material=P_MATS[v], velocities=[vel], angular_velocities=[w])
            probes.append((pid + 1, "pair", v, n, xi, vel, w, pid))
            pid += 2
    for wk, (name, wall, sites) in enumerate(walls):
        sc.add_wall(wall, material=WALL_MATS[name], name=name)
        for s, (p, n) in enumerate(sites):
            v = variants[(s // 2) % 3]
            slide = s % 2 == 1
            t1 = np.cross(n, [0.3, 0.5, 0.8])
            t1 /= np.linalg.norm(t1)
            t2 = np.cross(n, t1)
            x = p + (R - DELTA) * n
            vel = -VN * n + (VT_SLIDE if slide else VT_STICK) * t1
            w = W_SLIDE * (0.8 * t2 + 0.6 * n) if slide else np.zeros(3)
            sc.add_particles(positions=[x], radii=R, material=P_MATS[v], velocities=[vel],
                             angular_velocities=[w])
            probes.append((pid, name, v, n, x, vel, w, None))
            pid += 1
        ov = _override(family, wk)
        sc.set_pair(P_MATS["scene"], WALL_MATS[name], **ov)
        run_pairs.append((P_MATS["run"], WALL_MATS[name], _override(family, wk + 7)))
    sc.set_pair(P_MATS["scene"], Q_MATS["scene"], **_override(family, 6))
    run_pairs.append((P_MATS["run"], Q_MATS["run"], _override(family, 13)))
    return sc, probes, run_pairs


DRIVERS = ([("full", "serial"), ("full", "step"), ("half", "serial"), ("half", "step"), ("half", "threaded")]
           if CPU else [("full", "device"), ("half", "device")])
# The cases: a covering of (family x driver), not the whole product. What a family tests (which pair row
# each term reads: the coefficient tables and the terms' ``apply``) is one ti.func, inlined the same way
# into every driver's kernel; what a driver tests (its loops, the history it carries, the list layout) is
# the same for every family with the same history, apart from one compile-time switch: a model with a
# history (Mindlin, rolling, twisting: "hertz") or without one ("hooke", "cohesive": ``has_history``
# False). So "hertz", the family with the most terms and the whole history, runs on every driver; "hooke"
# and "cohesive" run once per layout each, on different drivers, so that each layout and four of the
# five CPU drivers also run a model without history (each (family, driver) pair left out exercises the
# same code as one kept: its family's terms on another driver, its driver with the other history-free
# family or with "hertz"). Each case builds and compiles its own engine (most of its time), so this is
# 9 engines instead of 15 on the CPU, 4 instead of 6 on an accelerator.
if CPU:
    CASES = ([("hertz",) + d for d in DRIVERS]
             + [("hooke", "full", "serial"), ("hooke", "half", "step"),
                ("cohesive", "full", "step"), ("cohesive", "half", "threaded")])
else:
    CASES = [("hertz",) + d for d in DRIVERS] + [("hooke",) + DRIVERS[0], ("cohesive",) + DRIVERS[1]]
assert {c[0] for c in CASES} == set(FAMILIES) and {c[1:] for c in CASES} == set(DRIVERS)


@pytest.mark.gpu_path
@pytest.mark.parametrize("family,layout,driver", CASES)
def test_conformance_matrix(family, layout, driver):
    half = layout == "half"
    if driver == "threaded" and runtime.cpu_threads() < 2:
        pytest.skip("the threaded block kernel needs taichidem.init(cpu_threads >= 2)")
    sc, probes, run_pairs = _build(family, half)
    kw = {} if not CPU else {"serial_below": 10 ** 9 if driver == "serial" else 0}
    if driver == "step" and half:
        kw["engine_options"] = EngineOptions(threaded_blocks=False)     # the coloured per-step kernels
    sim = td.Simulation(sc, _model(family, half), dt=DT, half_list=half, **kw)
    e = sim.engine
    assert e.half == half
    if CPU:
        assert sim.serial_steps == (driver == "serial")
        if half and driver != "serial":
            assert e.threaded_blocks == (driver == "threaded")
    for a, b, ov in run_pairs:
        sim.set_pair(a, b, **ov)
    sim.run(steps=1)
    if CPU:
        assert sim.step_paths == {"serial": int(driver == "serial"), "parallel": int(driver != "serial")}
    s = sim.snapshot()
    assert len(s["id"]) == sum(1 if p[7] is None else 2 for p in probes)     # none lost
    F, T, m = s["force"], s["torque"], s["mass"]
    assert np.allclose(m[[p[0] for p in probes]], Ij_of(R) / (0.4 * R * R), rtol=1e-12)
    mats = sc.materials
    pairs_tab = sc.pair_properties()
    bad = []
    for pid, where, v, n, x, vel, w, partner in probes:
        k = list(WALL_MATS).index(where) if partner is None else 6
        other = WALL_MATS[where] if partner is None else Q_MATS[v]
        pp0 = _mixed(P_MATS[v], other)
        if v == "scene":
            pp0.update(_override(family, k))
        pp = dict(pp0)
        if v == "run":
            pp.update(_override(family, k + 7))
        # the scene's own table agrees with the reference mixing (a check of the reference, not the engine)
        ia, ib = mats.index(P_MATS[v]), mats.index(other)
        for key in FAMILIES[family]:
            assert pairs_tab[ia][ib][key] == pytest.approx(pp[key], rel=1e-12), (key, where, v)
        if partner is None:
            ref_i, _ = _reference(family, half, pp0, pp, n, vel, w, R)
            checks = [(pid,) + ref_i]
        else:
            ref_i, ref_j = _reference(family, half, pp0, pp, n, vel, w, R, np.zeros(3), np.zeros(3), 0.8 * R)
            checks = [(pid,) + ref_i, (partner,) + ref_j]
        for q, Fq, Tq in checks:
            ef = np.linalg.norm(F[q] - Fq) / np.linalg.norm(Fq)
            et = np.linalg.norm(T[q] - Tq) / max(np.linalg.norm(Tq), 1e-300) if np.linalg.norm(Tq) > 0 \
                else np.linalg.norm(T[q])
            if not (ef < _TOL and et < _TOL):
                bad.append(f"{where} ({v}, {'sliding' if np.linalg.norm(vel - (vel @ n) * n) > 1 else 'sticking'}, "
                           f"particle {q}): force {F[q]} vs {Fq} (rel {ef:.2e}), torque {T[q]} vs {Tq} (rel {et:.2e})")
    assert not bad, "\n".join(bad)
