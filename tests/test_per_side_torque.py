"""Terms whose torque follows each sphere's own side (``Term.per_side_torque``: EDEM's constant
directional torque rolling, ``RollingConstantTorque(convention="edem")``) on the half neighbour list:
each pair is evaluated once, by its owner, and the term is applied to both sides of the pair in that
visit (``ContactModel.evaluate_pair``), so these models run on the threaded block kernel too. Checked
against the two-sided full list (the layout they used before), serial against threaded drivers bit for
bit, against the analytic torque of a sphere rolling on a plate, and the layout and path choice."""
import math

import numpy as np
import pytest

import taichidem as td
from taichidem import runtime
from taichidem.engine import EngineOptions
from helpers import serial_then_parallel
from test_full_list import L, _box

M = td.models
RHO, E_Y, NU, MU_R = 2500.0, 1e8, 0.3, 0.2


def _ct(twist=False, **kw):
    """Hertz–Mindlin with EDEM constant-torque rolling (and, with ``twist``, SDS twisting: a
    pair-symmetric torque term next to the per-side one)."""
    return M.ContactModel(normal=M.NormalHertz(), damping=M.DampingRestitution(), tangential=M.TangentialMindlin(),
                          rolling=M.RollingConstantTorque(**kw), twisting=M.TwistingSDS() if twist else None)


def _mat():
    return td.Material("m", density=RHO, youngs_modulus=E_Y, poisson_ratio=NU, restitution=0.5, friction=0.5,
                       rolling_friction=MU_R)


def _falling(model, half=None, seed=5, n=1400, **kw):
    """Moving, spinning, frictional spheres under gravity between two walls (the scene of
    test_half_list._falling), with ``model``."""
    x, r = _box(seed=seed, grow=1.02, n=n)
    rng = np.random.default_rng(1)
    v = rng.normal(0, 0.5, x.shape)
    w = rng.normal(0, 2e4, x.shape)
    mat = _mat()
    sc = td.Scene(bounds=([0, 0, 0], L), periodic=(True, True, False), gravity=(0, 0, -9.81))
    sc.add_particles(positions=x, radii=r, material=mat, velocities=v, angular_velocities=w)
    sc.add_wall(td.geometry.WallPlane(origin=[0, 0, 0], normal=[0, 0, 1]), material=mat)
    sc.add_wall(td.geometry.WallPlane(origin=[0, 0, L[2]], normal=[0, 0, -1]), material=mat)
    # overlaps up to ~6 % of the smaller radius and violent random speeds on purpose: guards off
    kw.setdefault("guards", "off")
    return td.Simulation(sc, model, dt=2e-8, half_list=half, **kw), r


def test_every_shipped_model_takes_the_half_list_and_the_threaded_path(f64):
    """The layout follows ``ContactModel.once_per_pair``; constant-torque rolling (EDEM form) is not
    pair-symmetric but is evaluated once per pair, so it gets the half list by default and, with several
    CPU threads, the threaded block kernel, which the path chooser then runs."""
    ct = _ct()
    assert not ct.pair_symmetric and ct.once_per_pair
    assert ct.rolling.per_side_torque and not M.RollingConstantTorque(convention="liggghts").per_side_torque
    for model in (ct, _ct(twist=True), M.hertz_mindlin()):
        assert model.once_per_pair
    sim, _ = _falling(ct, serial_below=0)
    assert sim.engine.half and sim.engine.per_side
    assert not _falling(M.hertz_mindlin(), n=300)[0].engine.per_side      # symmetric: the old code path
    if runtime.cpu_threads() > 1:
        assert sim.engine.threaded_blocks
        sim.run(steps=100)
        assert sim.step_paths.get("parallel", 0) > 0, sim.step_paths
    # the full list stays available on request
    assert not _falling(ct, half=False, n=300)[0].engine.half


def test_per_side_declaration_needs_no_history_and_a_torque():
    """A per-side term is applied to the partner's mirrored record without a history of its own: a
    term declaring it with a history (or without a torque) is refused when the model is built."""
    class Bad(M.RollingConstantTorque):
        name = "BadPerSideRolling"
        history_size = 1
        history_parity = (1,)

    with pytest.raises(TypeError, match="per_side_torque=True, which needs history_size=0"):
        M.ContactModel(normal=M.NormalHertz(), rolling=Bad())


def test_half_list_matches_the_full_list(f64):
    """600 steps with rebuilds (and pairs changing owner): the half list with the per-side evaluation
    against the two-sided full list, for a model with a per-side torque term (rolling) next to a
    pair-symmetric one (twisting). Each side's torque is computed from the same numbers in both
    layouts; only the order of the sums over a particle's contacts differs, so the runs agree to
    round-off growing through this mildly chaotic flow: 1e-9 r_min in position, 1e-7 of the largest
    spin in ω, 1e-6 of the largest torque (the bounds of test_half_list's half-against-full test). A
    partner given minus the owner's rolling torque (the pair-symmetric treatment) instead of its own
    differs by |R_i - R_j|/R ~ 0.5 of the rolling torque, far above these bounds."""
    snaps = {}
    for half in (True, False):
        sim, r = _falling(_ct(twist=True), half=half, serial_below=0)
        assert sim.engine.half is half
        sim.run(steps=600)
        assert sim.n_rebuilds > 2
        snaps[half] = sim.snapshot()
    a, b = snaps[True], snaps[False]
    assert np.abs(a["position"] - b["position"]).max() < 1e-9 * r.min()
    ws = np.abs(b["angular_velocity"]).max()
    assert np.abs(a["angular_velocity"] - b["angular_velocity"]).max() < 1e-7 * ws
    ts = np.abs(b["torque"]).max()
    assert np.abs(a["torque"] - b["torque"]).max() < 1e-6 * ts


@pytest.mark.parametrize("threaded_blocks", [True, False])
def test_threaded_and_serial_paths_give_the_same_bits(f64, threaded_blocks):
    """The serial block kernel and the parallel path (one launch per block, k_block_threaded, or one
    k_step per step) visit the chunks in the same order and make the same per-side evaluations: the same
    trajectories bit for bit, through several rebuilds."""
    opts = EngineOptions(threaded_blocks=threaded_blocks)
    sim, _ = _falling(_ct(twist=True), seed=9, serial_below=10_000, engine_options=opts)
    if runtime.cpu_threads() > 1:
        assert sim.engine.threaded_blocks is threaded_blocks

    def run(sim):
        sim.run(steps=300)
        assert sim.n_rebuilds > 1                    # (the start state's count is restored)
    snaps = serial_then_parallel(sim, run)
    for k in ("position", "velocity", "angular_velocity", "force", "torque"):
        np.testing.assert_array_equal(snaps[0][k], snaps[1][k], err_msg=k)


def test_atomics_path_matches_the_chunks(f64):
    """GPU backends add the reactions with atomics; forced on the CPU it agrees with the coloured chunks
    to round-off (the order of the atomic sums varies: the bounds of the half-against-full test)."""
    out = []
    for atomic in (True, False):
        sim, r = _falling(_ct(), seed=6, serial_below=0, engine_options=EngineOptions(half_list_atomics=atomic))
        assert sim.engine.atomic_reactions is atomic and sim.engine.per_side
        sim.run(steps=300)
        out.append(sim.snapshot())
    assert np.abs(out[0]["position"] - out[1]["position"]).max() < 1e-9 * r.min()
    ts = np.abs(out[1]["torque"]).max()
    assert np.abs(out[0]["torque"] - out[1]["torque"]).max() < 1e-6 * ts


# a sphere of radius R_S rolling on a "plate": a sphere of radius R_P = 50 R_S (locally flat at the
# contact: its curvature changes R* by 2 %, which the formula carries), both mobile, so the plate's torque
# comes from the partner's side of the half list
R_S, R_P = 20e-6, 1e-3


@pytest.mark.parametrize("small_owns", [True, False])
def test_rolling_torque_on_a_sphere_rolling_on_a_plate(f64, small_owns):
    """No tangential term, no damping: the normal force is Hertz's F_n = 4/3 E* sqrt(R*) δ^1.5 and the
    only torques are the rolling ones, |τ| = μ_r F_n R_i on each sphere with its own radius (EDEM form),
    against ω_r = ω_i − ω_j on the sphere and ω_j − ω_i on the plate. The plate's torque is 50 times the
    sphere's: the partner's own lever arm, not the owner's. Both orders of the two spheres (either one
    owns the pair). Tolerance: the torque is evaluated with the predicted ω of the step, the reference
    with the snapshot's ω; they differ by ½ dt τ/I, 2e-6 of ω here (dt 1e-12 s)."""
    mat = _mat()
    es = E_Y / (2 * (1 - NU ** 2))
    delta = 1e-3 * R_S
    zc = 1.5e-3
    x_plate = [1.5e-3, 1.5e-3, zc]
    x_ball = [1.5e-3, 1.5e-3, zc + R_P + R_S - delta]
    w_ball, w_plate = np.array([3e4, -1e4, 0.0]), np.array([0.0, 2e2, 5e1])
    sc = td.Scene(bounds=([0, 0, 0], [3e-3, 3e-3, 3e-3]), gravity=(0, 0, 0))
    order = [(x_ball, R_S, w_ball), (x_plate, R_P, w_plate)]
    if not small_owns:
        order = order[::-1]
    for x, r, w in order:
        sc.add_particles(positions=[x], radii=r, material=mat, angular_velocities=[w])
    model = M.ContactModel(normal=M.NormalHertz(), rolling=M.RollingConstantTorque())
    sim = td.Simulation(sc, model, dt=1e-12)
    assert sim.engine.half and sim.engine.per_side
    sim.run(steps=1)
    s = sim.snapshot()
    ib = int(np.argmin(s["radius"]))
    ip = 1 - ib
    d = s["position"][ib] - s["position"][ip]
    n = d / np.linalg.norm(d)
    dl = R_S + R_P - np.linalg.norm(d)
    fn = 4 / 3 * es * math.sqrt(R_S * R_P / (R_S + R_P)) * dl ** 1.5
    np.testing.assert_allclose(np.linalg.norm(s["force"][ib]), fn, rtol=1e-9)   # no damping: Hertz alone
    w = s["angular_velocity"]
    wr = (w[ib] - w[ip]) - (w[ib] - w[ip]).dot(n) * n
    u = wr / np.linalg.norm(wr)
    np.testing.assert_allclose(s["torque"][ib], -MU_R * fn * R_S * u, rtol=1e-5, atol=1e-5 * MU_R * fn * R_S)
    np.testing.assert_allclose(s["torque"][ip], MU_R * fn * R_P * u, rtol=1e-5, atol=1e-5 * MU_R * fn * R_P)
