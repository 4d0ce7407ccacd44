"""The block-by-block choice between the serial block kernel and the parallel per-step kernels
(``taichidem.engine.PathChooser``): pure bookkeeping, checked with made-up block times [s/step].
The two paths are bit-identical (tests/test_serial_meshes.py), so only the run time depends on it."""
from taichidem.engine import BlockPath, PathChooser

SERIAL, PARALLEL = BlockPath.SERIAL, BlockPath.PARALLEL


def _drive(ch, cost, n_of=lambda b: 10_000, blocks=200):
    """Run ``blocks`` blocks; ``cost(path, b)`` gives the seconds per step of block ``b``. Returns the
    chosen paths in order."""
    seen = {SERIAL: 0, PARALLEL: 0}
    out = []
    for b in range(blocks):
        p = ch.choose(n_of(b))
        seen[p] += 1
        ch.record(p, cost(p, b), counted=seen[p] > 1)
        out.append(p)
    return out


def test_first_six_blocks_alternate_then_the_faster_path_runs():
    ch = PathChooser()
    out = _drive(ch, lambda p, b: 1.0e-3 if p == SERIAL else 2.0e-3, blocks=40)
    assert out[:6] == [SERIAL, PARALLEL] * 3
    # the parallel path (2x slower) is tried after 4 blocks, then after (2 - 1) / 0.05 = 20
    assert out[6:10] == [SERIAL] * 4
    assert out[10] == PARALLEL
    assert out[11:31] == [SERIAL] * 20 and out[31] == PARALLEL


def test_trials_cost_five_percent_whatever_the_ratio():
    """A trial r times slower costs r - 1 blocks; one every (r - 1) / 0.05 blocks (at least 4, at most
    64: a path 10x slower is still tried every 65th block)."""
    for r, wait in ((1.2, 4), (2.0, 20), (3.0, 40), (10.0, 64)):
        out = _drive(PathChooser(), lambda p, b: 1.0e-3 if p == SERIAL else r * 1.0e-3, blocks=300)
        trials = [b for b, p in enumerate(out) if p == PARALLEL and b >= 6]
        assert trials[:3] == [10, 11 + wait, 12 + 2 * wait], r
        if r <= 3.0:                       # below the 64-block cap
            extra = sum(r - 1.0 for b in trials) / 300     # blocks lost to trials, per block
            assert extra <= 0.05 * 1.3, r  # 5 % by design; 1.3: the first trial comes after only 4


def test_a_path_that_becomes_faster_is_found_within_its_wait():
    """The parallel path is 2x faster in a dense start, 10x slower later (a heap that thins out): the
    serial trial after the change switches to it, and the parallel path is then tried only after 64."""
    def cost(p, b):
        if b < 12:
            return 2.0e-3 if p == SERIAL else 1.0e-3
        return 0.1e-3 if p == SERIAL else 1.0e-3
    out = _drive(PathChooser(), cost, blocks=120)
    assert out[6:10] == [PARALLEL] * 4 and out[10] == SERIAL       # 2x slower then: next after 20
    assert out[11:31] == [PARALLEL] * 20
    assert out[31] == SERIAL                           # faster now: switch, the other tried after 4
    assert out[32:36] == [SERIAL] * 4 and out[36] == PARALLEL
    assert out[37:101] == [SERIAL] * 64 and out[101] == PARALLEL


def test_old_fast_times_of_the_other_path_cost_one_block_only():
    """Sparse start: serial 0.5 ms, parallel 1 ms per step. Then both slow down (serial 2 ms, parallel
    5 ms): the first serial block after the alternation replaces the serial path's old times, so the
    parallel path's old 1 ms makes it look faster. One block on it refreshes its time, and the serial
    path is back at once (keeping the old times instead costs three blocks on each side)."""
    def cost(p, b):
        if b < 6:
            return 0.5e-3 if p == SERIAL else 1.0e-3
        return 2.0e-3 if p == SERIAL else 5.0e-3
    out = _drive(PathChooser(), cost, blocks=50)
    assert out[6] == SERIAL                            # 2 ms now replaces its 0.5 ms entries
    assert out[7] == PARALLEL                          # the old 1 ms entry of the parallel path
    assert out[8:10] == [SERIAL] * 2                   # 5 ms measured: back at once
    assert out[10] == PARALLEL and out[11:41] == [SERIAL] * 30    # trial: 2.5x slower, next after 30


def test_a_halved_particle_count_triggers_a_trial_at_once():
    out = _drive(PathChooser(), lambda p, b: 1.0e-3 if p == SERIAL else 3.0e-3,
                 n_of=lambda b: 20_000 if b < 30 else 9_000, blocks=40)
    assert out[10] == PARALLEL                         # the regular trial; 3x slower: next after 40
    assert out[11:30] == [SERIAL] * 19
    assert out[30] == PARALLEL                         # 9,000 < 20,000 / 2: tried again at once
    assert out[31] == SERIAL


def test_compiling_blocks_are_not_counted():
    ch = PathChooser()
    ch.choose(100)
    ch.record(SERIAL, 5.0, counted=False)              # a compile
    assert ch.times[SERIAL] == []
    ch.choose(100)
    ch.record(PARALLEL, 1e-3)
    assert ch.times[PARALLEL] == [1e-3]


def test_short_blocks_are_timed_apart_from_full_blocks(f64):
    """A run stepped one step at a time (a warm-up, a viewer) must not decide the path of its later full
    blocks: blocks shorter than ``Simulation.SHORT_BLOCK`` steps go to a chooser of their own."""
    import numpy as np
    import taichidem as td
    from taichidem.geometry import WallPlane
    mat = td.Material("m", density=2500.0, youngs_modulus=1e7, poisson_ratio=0.3, restitution=0.5, friction=0.3)
    sc = td.Scene(bounds=([0, 0, 0], [1e-3, 1e-3, 1e-3]), gravity=(0, 0, -9.81))
    g = (np.arange(4) + 0.5) * 2.5e-4
    x = np.array([[a, b, c] for a in g for b in g for c in g[:2]])
    sc.add_particles(positions=x, radii=np.full(len(x), 5e-5), material=mat)
    sc.add_wall(WallPlane(origin=[0, 0, 0], normal=[0, 0, 1]), material=mat, name="floor")
    sim = td.Simulation(sc, td.models.hertz_mindlin(), dt=1e-7)
    sim._auto_path = True                      # (auto mode needs several threads; the routing does not)
    seen = []                                  # (chooser, path) of every timed block

    def spy(name, record):
        def rec(path, seconds_per_step, counted=True):
            seen.append((name, path))
            return record(path, seconds_per_step, counted)
        return rec
    for name in ("_paths", "_paths_short"):
        ch = getattr(sim, name)
        ch.record = spy(name, ch.record)
    for _ in range(5):
        sim.run(steps=1)
    sim.run(steps=sim.SHORT_BLOCK - 1)
    assert [c for c, _ in seen] == ["_paths_short"] * 6
    assert sim._paths.blocks == 0 and sim._paths_short.blocks == 6
    kb = sim.engine.pose_block
    sim.run(steps=3 * kb)                      # three full blocks
    # the full blocks start their own alternation (serial, parallel, serial), whatever the short ones did
    assert seen[6:] == [("_paths", SERIAL), ("_paths", PARALLEL), ("_paths", SERIAL)]
    assert sim._paths.blocks == 3
    assert sim.step_paths == {"serial": 5, "parallel": 4}
