"""Conformance of every registered contact term (``models.registered_terms()``), one compiled probe per
term example (``Term.examples()``) and precision: a term registered anywhere is covered here without
editing this file.

Each example sits in a model with the least it needs around it (``NormalHertz`` for a term of another
slot) and is evaluated on ten contact records for six steps, each record keeping its own history:

* zero force and torque beyond the model's declared ``reach`` (pair and wall), at every step;
* action = reaction for a pair-symmetric term: the record seen from j (normal, tangential velocity and
  relative spin negated, the two materials exchanged, j's own radius, inertia and spin) gives the same
  normal force along its own normal and the opposite tangential force and torque, at every step, and its
  history is the declared ``history_parity`` times i's (a sticking and a sliding contact); for a
  ``per_side_torque`` term (evaluated per side on the half list) the same for the forces, and no history;
* finite outputs and history at overlaps of +-1e-12 R (pair and wall);
* float32 and float64 agree (same records, a fresh runtime in each precision).
"""
import math
import os

import numpy as np
import pytest

import taichidem as td
from taichidem import models, runtime
from term_probe import BATCH_IN, BATCH_OUT, BatchProbe

RI, RJ = 1.0e-4, 6.0e-5                 # radii of i and j [m]
RS = RI * RJ / (RI + RJ)                # R* [m]
RHO = 2500.0                            # density [kg/m^3]
MI, MJ = (RHO * 4.0 / 3.0 * math.pi * r ** 3 for r in (RI, RJ))
MS = MI * MJ / (MI + MJ)                # m* [kg]
II, IJ = 0.4 * MI * RI ** 2, 0.4 * MJ * RJ ** 2
DT = 1e-7                               # [s]
STEPS = 6
N = np.array([1.0, 2.0, 2.0]) / 3.0     # contact normal, from j to i
T = np.array([2.0, -1.0, 0.0]) / math.sqrt(5.0)   # a tangent (T . N = 0)
WI, WJ = np.array([300.0, -200.0, 500.0]), np.array([-100.0, 400.0, 250.0])    # spins [rad/s]
DELTA = 2e-3 * RS                       # overlap of the touching records [m]
VN = -0.05                              # approach speed [m/s]
VT_STICK, VT_SLIDE = 0.02, 3.0          # slip speeds [m/s]: below / far above the Coulomb limit
# i side, j side; records 0-3 are the two mirrored pairs (stick, slide)
PAIRS = ((0, 1), (2, 3))


def _materials():
    kw = dict(density=RHO, rolling_friction=0.1, twisting_friction=0.05, surface_energy=0.05,
              surface_tension=0.07, contact_angle=0.3, liquid_volume=1e-15)
    return (td.Material("a", youngs_modulus=5e7, poisson_ratio=0.25, restitution=0.6, friction=0.5,
                        stiffness=50.0, **kw),
            td.Material("b", youngs_modulus=8e7, poisson_ratio=0.3, restitution=0.8, friction=0.3,
                        stiffness=80.0, **kw),
            td.Material("w", youngs_modulus=2e8, poisson_ratio=0.3, restitution=0.7, friction=0.4,
                        stiffness=120.0, **kw))


def _scene():
    sc = td.Scene(bounds=((0, 0, 0), (1e-3, 1e-3, 1e-3)), gravity=(0, 0, 0))
    for m in _materials():
        sc.add_material(m)
    return sc


def _row(n, delta, Rs, ms, Ri, vn, vt, wi, wrel, Ii):
    r = dict(nx=n[0], ny=n[1], nz=n[2], delta=delta, Rs=Rs, ms=ms, Ri=Ri, vn=vn, vtx=vt[0], vty=vt[1],
             vtz=vt[2], wix=wi[0], wiy=wi[1], wiz=wi[2], wrx=wrel[0], wry=wrel[1], wrz=wrel[2], Ii=Ii, dt=DT)
    return [r[k] for k in BATCH_IN]


def _records(reach):
    """(rows, ints) of the ten records; ``reach`` [m] the model's reach for radius_max = RI."""
    rows, ints = [], []
    wrel = WI - WJ
    for vt in (VT_STICK, VT_SLIDE):
        rows.append(_row(N, DELTA, RS, MS, RI, VN, vt * T, WI, wrel, II))
        ints.append((0, 1, 0))
        rows.append(_row(-N, DELTA, RS, MS, RJ, VN, -vt * T, WJ, -wrel, IJ))      # the same contact from j
        ints.append((1, 0, 0))
    rows.append(_row(N, DELTA, RI, MI, RI, VN, VT_STICK * T, WI, WI, II))       # 4: wall contact
    ints.append((0, 2, 1))
    gap = reach * 1.001 + 1e-6 * RI
    rows.append(_row(N, -gap, RS, MS, RI, VN, VT_SLIDE * T, WI, wrel, II))     # 5: pair beyond reach
    ints.append((0, 1, 0))
    rows.append(_row(N, -gap, RI, MI, RI, VN, VT_SLIDE * T, WI, WI, II))       # 6: wall beyond reach
    ints.append((0, 2, 1))
    for d in (1e-12 * RI, -1e-12 * RI):                                        # 7, 8: tiny overlaps
        rows.append(_row(N, d, RS, MS, RI, VN, VT_STICK * T, WI, wrel, II))
        ints.append((0, 1, 0))
    rows.append(_row(N, 1e-12 * RI, RI, MI, RI, VN, VT_STICK * T, WI, WI, II))  # 9: tiny overlap, wall
    ints.append((0, 2, 1))
    return np.array(rows), np.array(ints)


def _model(term):
    if term.slot == "normal":
        return models.ContactModel(normal=term)
    if term.slot == "cohesion":
        return models.ContactModel(normal=models.NormalHertz(), cohesion=term)
    return models.ContactModel(normal=models.NormalHertz(), **{term.slot: term})


def _examples():
    out = []
    for name, cls in models.registered_terms().items():
        try:
            n = len(cls.examples())
        except TypeError:       # the constructor needs arguments: the test says to override examples()
            n = 1
        for k in range(n):
            out.append(pytest.param(cls, k, id=f"{name}-{k}"))
    return out


def _run(cls, k):
    try:
        term = cls.examples()[k]
    except TypeError as e:
        raise TypeError(f"{cls.__name__}.examples() failed ({e}); a term whose constructor needs arguments "
                        f"overrides the classmethod examples()") from e
    model = _model(term)
    probe = BatchProbe(model, _scene(), 10)
    reach = probe.reach(RI)
    rows, ints = _records(reach)
    outs, hists = [], []
    for _ in range(STEPS):
        outs.append(probe.step(rows, ints))
        hists.append(probe.history[:, :model.history_size].copy())
    return {"model": model, "reach": reach, "out": np.array(outs), "hist": np.array(hists)}


_CACHE = {}


def _results(cls, k, precision, batch=True):
    """Results of example k of ``cls`` in ``precision``, cached: a fresh runtime costs seconds, so the
    first float32 request computes every float64 result still missing before it switches (a test worker
    then switches once, whichever f64 tests it ran)."""
    key = (cls, k, precision)
    if key not in _CACHE:
        if batch and precision == "f32" and runtime.precision() == "f64":
            for p in _examples():
                c, j = p.values
                if (c, j, "f64") not in _CACHE:
                    _CACHE[(c, j, "f64")] = _run(c, j)
        if runtime.precision() != precision:
            td.init(arch=os.environ.get("TAICHIDEM_ARCH", "cpu"), precision=precision)
        _CACHE[key] = _run(cls, k)
    return _CACHE[key]


@pytest.fixture(scope="module", autouse=True)
def _back_to_f64():
    yield
    if runtime.precision() != "f64":
        td.init(arch=os.environ.get("TAICHIDEM_ARCH", "cpu"), precision="f64")


FN, FT, TQ = BATCH_OUT.index("fn"), slice(6, 9), slice(9, 12)


@pytest.mark.parametrize("cls,k", _examples())
def test_term_f64(cls, k):
    r = _results(cls, k, "f64")
    out, hist = r["out"], r["hist"]
    term = r["model"].terms[-1] if cls.slot != "normal" else r["model"].normal
    # beyond reach: nothing at all, exactly, at every step (pair and wall)
    for rec in (5, 6):
        assert np.all(out[:, rec, [FN, 4, 5]] == 0.0), (rec, out[:, rec])
        assert np.all(out[:, rec, 6:12] == 0.0), (rec, out[:, rec])
    # finite at tiny overlaps, and everywhere
    assert np.isfinite(out).all() and np.isfinite(hist).all()
    # the touching records do touch (the probe would otherwise test nothing)
    assert np.all(out[:, 0, 4] == 1.0) and np.all(out[:, 4, 4] == 1.0)
    if not term.pair_symmetric:
        if term.per_side_torque:
            # a per-side term (evaluated on the half list by applying it to j's mirrored record, which is
            # what the record seen from j here is): it must leave the forces mirrored (action = reaction)
            # and keep no history; its torque follows each side (no condition)
            assert term.history_size == 0
            for i, j in PAIRS:
                scale_f = np.abs(out[:, i, [FN, 6, 7, 8]]).max() + 1e-300
                np.testing.assert_allclose(out[:, j, FN], out[:, i, FN], rtol=0, atol=1e-12 * scale_f)
                np.testing.assert_allclose(out[:, j, FT], -out[:, i, FT], rtol=0, atol=1e-12 * scale_f)
        return
    # action = reaction, and the history seen from j is parity x the history seen from i. In exact
    # arithmetic the two sides compute the same numbers up to sign (every input is the same or negated);
    # 1e-12 relative covers a compiler reordering of the sums
    par = np.array(r["model"].history_parity(), float)
    for i, j in PAIRS:
        scale_f = np.abs(out[:, i, [FN, 6, 7, 8]]).max() + 1e-300
        scale_t = np.abs(out[:, i, TQ]).max() + 1e-300
        np.testing.assert_allclose(out[:, j, FN], out[:, i, FN], rtol=0, atol=1e-12 * scale_f)
        np.testing.assert_allclose(out[:, j, FT], -out[:, i, FT], rtol=0, atol=1e-12 * scale_f)
        np.testing.assert_allclose(out[:, j, TQ], -out[:, i, TQ], rtol=0, atol=1e-12 * scale_t)
        if par.size:
            scale_h = np.abs(hist[:, i]).max() + 1e-300
            np.testing.assert_allclose(hist[:, j], par * hist[:, i], rtol=0, atol=1e-12 * scale_h)


# f32 against f64: every force and torque of the touching records (0-4) within 2e-4 of the largest of
# its kind in that record. f32 rounds at 6e-8 relative; the Hertz force, the tangential spring summed
# over six steps and the JKR Newton solve (tolerance 1e-7 in f32, a difference of two terms of the size
# of the pull-off) lose up to a few hundred ulps; a wrong precision cast (an f32 table read as f64, a
# constant truncated) shows as 1e-3 or more.
F32_TOL = 2e-4


@pytest.mark.parametrize("cls,k", _examples())
def test_term_f32_matches_f64(cls, k, batch=True):
    r64 = _results(cls, k, "f64")
    r32 = _results(cls, k, "f32", batch)
    a, b = r64["out"], r32["out"]
    assert np.isfinite(b).all() and np.isfinite(r32["hist"]).all()
    for rec in range(5):
        np.testing.assert_array_equal(b[:, rec, 4:6], a[:, rec, 4:6])      # touch and bond flags
        for cols in ([FN], [6, 7, 8], [9, 10, 11]):
            scale = np.abs(a[:, rec, cols]).max()
            if scale == 0:
                assert np.all(b[:, rec, cols] == 0), (rec, cols)
                continue
            err = np.abs(b[:, rec, cols] - a[:, rec, cols]).max() / scale
            assert err < F32_TOL, (rec, cols, err)
    for rec in (5, 6):
        assert np.all(b[:, rec, [FN, 4, 5, 6, 7, 8, 9, 10, 11]] == 0.0)
