"""Run guards (taichidem.guards) on mesh walls, on wall overlaps while running and after a restore.

Steel spheres of the helpers (R = 50 um, E = 2.1 GPa, nu = 0.3); mesh plates are trimesh boxes built
through the public API (``WallMesh.from_trimesh``)."""
import math
import warnings

import numpy as np
import pytest
from helpers import RADIUS as R, effective_modulus, steel

import taichidem as td
from taichidem.geometry import WallPlane
from taichidem.guards import RunGuardError, RunGuardWarning
from taichidem.io import save_checkpoint
from taichidem.simulation import rayleigh_time

MU = 0.3
MAT = steel(0.5, MU)
T_R = rayleigh_time(R, MAT.density, MAT.shear_modulus, MAT.poisson_ratio)


# ------------------------------------------------------------------ energy guard after a restore
def _bounce(dt="auto", guards=None, height=1.5):
    """One sphere ``height`` R above a floor plane moving down at 1 m/s, no gravity: a closed scene."""
    sc = td.Scene(bounds=([0, 0, -1e-3], [1e-3, 1e-3, 2e-3]), gravity=(0, 0, 0))
    sc.add_wall(WallPlane(origin=[0, 0, 0], normal=[0, 0, 1]), material=MAT, name="floor")
    sc.add_particles(positions=[[5e-4, 5e-4, height * R]], radii=R, material=MAT, velocities=[[0, 0, -1.0]])
    return td.Simulation(sc, td.models.hertz_mindlin(), dt=dt, guards=guards)


def test_restored_mid_contact_budget_holds_the_elastic_energy_and_does_not_fire(tmp_path):
    sim = _bounce()
    assert sim.guard_report()["closed"]
    # run into the contact: 0.5 R of approach at 1 m/s, then half of a contact time (its deepest part)
    sim.run(steps=int(round((0.5 * R / 1.0 + 0.5 * sim.dt_info["contact_time"]) / sim.dt)))
    s = sim.snapshot()
    delta = R - s["position"][0, 2]
    assert delta > 0.005 * R                              # in contact, deep
    ck = save_checkpoint(sim, str(tmp_path / "mid.h5"))
    res = _bounce().restore(ck)
    g = res._guards
    # the reference is the restored state's energy plus the Hertz elastic energy of the overlap with
    # the floor (same material: E* from the helpers' mixing rule, R* = R), with the tangential allowance
    ke = 0.5 * s["mass"][0] * float(np.sum(s["velocity"][0] ** 2))
    u_el = 8 / 15 * effective_modulus() * math.sqrt(R) * delta ** 2.5
    assert g.restored_elastic == pytest.approx(u_el * (1 + 2 * MU ** 2), rel=1e-9)
    assert g.e0 == pytest.approx(ke + u_el * (1 + 2 * MU ** 2), rel=1e-9)   # no gravity: no potential
    # the stored energy comes back as kinetic energy after the rebound (e = 0.5 of the impact's): with
    # the restored kinetic energy alone as the budget this would fire; with the elastic energy it must not
    with warnings.catch_warnings():
        warnings.simplefilter("error", RunGuardWarning)
        res.run(steps=400)
    v_out = float(res.snapshot()["velocity"][0, 2])
    assert v_out > 0.3 and 0.5 * s["mass"][0] * v_out ** 2 > 10 * ke      # rebounded; far above ke alone


def test_energy_guard_off_after_a_restore_it_cannot_budget_is_logged(tmp_path, caplog):
    sim = _bounce()
    sim.run(steps=5)
    sim.model.normal.contact_time_law = "other"      # a normal law whose elastic energy is not known
    with caplog.at_level("INFO", logger="taichidem"):
        sim._guards.restart()                        # what load_state_dict calls after a restore
    assert sim._guards.e0 is None and "energy guard off after the restore at step 5" in caplog.text
    assert "contact-time law 'other'" in caplog.text


def test_a_blow_up_after_a_restore_is_caught_by_the_energy_guard(tmp_path):
    # dt = 2 T_R from 1.05 R: the restitution becomes 1.41 instead of 0.5 (the stress sweep's case,
    # docs/reliability.md); the run resumes from a checkpoint taken before the contact, so only the
    # energy budget of the resumed run can catch it (the speed limit is 10 m/s here)
    kw = dict(dt=2 * T_R, guards={"dt": "warn"}, height=1.05)
    with pytest.warns(RunGuardWarning, match="exceeds the critical step"):
        sim = _bounce(**kw)
    sim.run(steps=1)
    ck = save_checkpoint(sim, str(tmp_path / "before.h5"))
    with pytest.warns(RunGuardWarning):
        res = _bounce(**kw).restore(ck)
    assert res._guards.restored_elastic == 0.0 and res._guards.e0 is not None
    with pytest.raises(RunGuardError) as ei:
        res.run(steps=60)
    assert ei.value.guard == "energy" and ei.value.step > 1, ei.value



# ------------------------------------------------------------------ mesh walls: start state and lost
def _plate(thickness=2 * R, name="plate"):
    """A 1 mm x 1 mm trimesh box plate with its top face at z = 0 (closed: watertight)."""
    import trimesh
    box = trimesh.creation.box(extents=[1e-3, 1e-3, thickness])
    box.apply_translation([5e-4, 5e-4, -0.5 * thickness])
    return td.geometry.WallMesh.from_trimesh(box, name=name)


def _open_plate():
    """Two triangles spanning the same square at z = 0 (an open mesh, as an STL surface is)."""
    v = np.array([[0, 0, 0], [1e-3, 0, 0], [1e-3, 1e-3, 0], [0, 1e-3, 0]])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")           # an open plate is not watertight (a warning)
        return td.geometry.WallMesh(v, np.array([[0, 1, 2], [0, 2, 3]]), name="sheet")


def _on_plate(wall, z, mat=MAT, velocities=None, gravity=(0, 0, -9.81)):
    sc = td.Scene(bounds=([0, 0, -1e-3], [1e-3, 1e-3, 1e-3]), gravity=gravity)
    sc.add_wall(wall, material=mat, name=wall.name)
    x = np.column_stack([np.linspace(2e-4, 8e-4, len(z)), np.full(len(z), 5e-4), z])
    sc.add_particles(positions=x, radii=R, material=mat, velocities=velocities)
    return sc


def test_start_inside_or_overlapping_a_mesh_plate_is_refused():
    from taichidem.guards import StartStateError
    # centre inside the closed plate (1 R below its top face): overlap 2 R with the top face
    with pytest.raises(StartStateError) as ei:
        td.Simulation(_on_plate(_plate(), [3 * R, -1.0 * R]), td.models.hertz_mindlin())
    e = ei.value
    assert e.check == "wall" and e.ids == [1] and "behind or inside wall 'plate'" in str(e)
    assert e.worst == pytest.approx(2.0, rel=1e-9)            # (R + 1 R) / R
    # 10 % of the radius into the top face (above the 5 % limit); 4 % and touching pass
    with pytest.raises(StartStateError) as ei:
        td.Simulation(_on_plate(_plate(), [0.9 * R, 0.96 * R, R]), td.models.hertz_mindlin())
    assert ei.value.ids == [0] and ei.value.worst == pytest.approx(0.1, rel=1e-9)
    assert "overlapping wall 'plate'" in str(ei.value)
    sc = _on_plate(_plate(), [0.96 * R, R, 3 * R])
    assert td.guards.check_start(sc.particle_arrays(), sc, td.guards.parse_guards(None)) == []


def test_start_behind_an_open_mesh_sheet_is_refused():
    from taichidem.guards import StartStateError
    # three spheres above the sheet, one 2.5 R below it: behind (an STL surface has no inside)
    with pytest.raises(StartStateError) as ei:
        td.Simulation(_on_plate(_open_plate(), [2 * R, 3 * R, 2 * R, -2.5 * R]), td.models.hertz_mindlin())
    assert ei.value.ids == [3] and "behind or inside wall 'sheet'" in str(ei.value)
    assert ei.value.worst == pytest.approx(3.5, rel=1e-9)


def test_relax_moves_spheres_out_of_a_closed_mesh_plate_and_an_open_sheet():
    """``guards={"start": "relax"}`` with mesh walls (issue 28): a closed trimesh box plate 4 R thick
    (top face at z = 0) with one sphere whose centre is 1 R inside it, one 10 % of R into its top face
    and a pair above it overlapping by 20 % of R; beside it an open sheet of two triangles at z = 0
    with one sphere 2.5 R behind it and two in front. The spheres in the plate and behind the sheet
    move along the line to the closest point on the mesh (here straight up, the nearest face being
    the top face / the sheet) until they touch: z = R to rounding, x and y unchanged; the pair is
    pushed apart; all start at rest; the start check then finds nothing, and a short run neither fires
    a guard nor removes a sphere."""
    from taichidem.guards import check_start, parse_guards
    sc = td.Scene(bounds=([0, 0, -1e-3], [2e-3, 1e-3, 1e-3]))
    sc.add_wall(_plate(thickness=4 * R), material=MAT, name="plate")
    v = np.array([[1.2e-3, 0, 0], [2e-3, 0, 0], [2e-3, 1e-3, 0], [1.2e-3, 1e-3, 0]])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")           # an open sheet is not watertight (a warning)
        sheet = td.geometry.WallMesh(v, np.array([[0, 1, 2], [0, 2, 3]]), name="sheet")
    sc.add_wall(sheet, material=MAT, name="sheet")
    x = np.array([[2e-4, 5e-4, -R], [4e-4, 5e-4, 0.9 * R], [6e-4, 5e-4, 3 * R], [6e-4 + 1.8 * R, 5e-4, 3 * R],
                  [1.5e-3, 5e-4, -2.5 * R], [1.4e-3, 3e-4, 2 * R], [1.7e-3, 7e-4, 3 * R]])
    sc.add_particles(positions=x, radii=R, material=MAT, velocities=np.full((7, 3), 0.01))
    found = check_start(sc.particle_arrays(), sc, parse_guards(None))
    assert sorted(f[0] for f in found) == ["overlap", "wall", "wall"]
    sim = td.Simulation(sc, td.models.hertz_mindlin(), guards={"start": "relax"})
    s = sim.snapshot()
    p = s["position"][np.argsort(s["id"])]
    # moved straight up to touch: exact but for the rounding of q + R u (a few ulp of 1e-4 m)
    np.testing.assert_allclose(p[[0, 1, 4], 2], R, rtol=1e-12)
    np.testing.assert_allclose(p[[0, 1, 4], :2], x[[0, 1, 4], :2], rtol=1e-12)
    assert np.linalg.norm(p[2] - p[3]) >= 2 * R * (1 - 1e-3)
    np.testing.assert_array_equal(p[[5, 6]], x[[5, 6]])               # clear of everything: not moved
    assert np.all(s["velocity"][np.isin(s["id"], [0, 1, 2, 3, 4])] == 0)
    assert not check_start({"position": s["position"], "radius": s["radius"], "fixed": s["fixed"]}, sc,
                           parse_guards(None))
    with warnings.catch_warnings():
        warnings.simplefilter("error", RunGuardWarning)
        sim.run(steps=300)
    assert sim.n_removed == 0 and not sim.guard_report()["warned"]


def test_a_sphere_tunnelling_through_a_mesh_plate_is_lost_not_an_open_boundary():
    # 100 m/s at dt = 2e-6 s: 4 R a step through a plate 2 R thick, out through the bottom of the domain
    sc = _on_plate(_plate(), [3 * R], velocities=[[0, 0, -100.0]], gravity=(0, 0, 0))
    with pytest.warns(RunGuardWarning, match="exceeds the critical step"):
        sim = td.Simulation(sc, td.models.hertz_mindlin(), dt=2e-6, guards={"dt": "warn"})
    with pytest.raises(RunGuardError) as ei:
        sim.run(steps=200)
    assert ei.value.guard == "lost" and ei.value.particle_id == 0 and "'plate'" in ei.value.quantity
    assert sim.guard_report()["removed_through_walls"] == 1 and sim.guard_report()["removed_open"] == 0


# ------------------------------------------------------------------ wall overlaps while running
SOFT = td.Material("soft", density=7800.0, youngs_modulus=5e3, poisson_ratio=0.3, restitution=0.5, friction=0.3)


@pytest.mark.parametrize("kind", ["plane", "mesh"])
def test_a_too_soft_sphere_sinking_into_a_wall_fires_the_overlap_guard(kind):
    # Hertz at rest under g = 1000 m/s^2: delta = (3 m g / (4 E* sqrt(R)))^(2/3) = 0.58 R for E = 5 kPa
    # (E* = E / (2 (1 - nu^2)) for two equal materials): far above the 0.25 R limit
    m = 4 / 3 * math.pi * R ** 3 * SOFT.density
    e_star = SOFT.youngs_modulus / (2 * (1 - SOFT.poisson_ratio ** 2))
    assert (3 * m * 1000 / (4 * e_star * math.sqrt(R))) ** (2 / 3) / R > 0.5
    wall = WallPlane(origin=[0, 0, 0], normal=[0, 0, 1]) if kind == "plane" else _plate()
    sc = td.Scene(bounds=([0, 0, -1e-3], [1e-3, 1e-3, 1e-3]), gravity=(0, 0, -1000.0))
    sc.add_wall(wall, material=SOFT, name="floor")
    sc.add_particles(positions=[[5e-4, 5e-4, R]], radii=R, material=SOFT)
    sim = td.Simulation(sc, td.models.hertz_mindlin())
    with pytest.raises(RunGuardError) as ei:
        sim.run(steps=3000)
    e = ei.value
    assert e.guard == "overlap" and e.particle_id == 0 and e.quantity == "overlap with wall 'floor' / radius"
    assert 0.25 < e.value < 1.0 and "too soft" in e.cause


def test_a_resting_bed_on_a_mesh_plate_fires_nothing():
    # 2 layers of 8 steel spheres touching a closed mesh plate, settling under gravity
    sc = td.Scene(bounds=([0, 0, -1e-3], [1e-3, 1e-3, 1e-3]))
    sc.add_wall(_plate(), material=MAT, name="plate")
    x = 1.5e-4 + 2.2 * R * np.arange(8)
    sc.add_particles(positions=np.column_stack([np.r_[x, x], np.full(16, 5e-4), np.r_[np.full(8, R),
                                                np.full(8, 3.2 * R)]]), radii=R, material=MAT)
    sim = td.Simulation(sc, td.models.hertz_mindlin())
    with warnings.catch_warnings():
        warnings.simplefilter("error", RunGuardWarning)
        sim.run(steps=1500)
    rep = sim.guard_report()
    assert sim.n_particles == 16 and rep["checks"] >= 1500 // 128 and not rep["warned"]
    # the largest wall overlap the scan measured: Hertz at rest under the weight of two spheres, tiny
    assert 0 < float(sim._guards.wo[:16].max()) < 1e-3


# ------------------------------------------------------------------ the cause of a pair overlap at a wall
def _stack(upper, *, lid_speed=None, g=0.0):
    """Two spheres of radius R stacked on a floor plane (the lower touching it, the upper touching the
    lower), and with ``lid_speed`` [m/s] a lid plane touching the upper one, moving down at that speed."""
    sc = td.Scene(bounds=([0, 0, -1e-3], [1e-3, 1e-3, 1e-3]), gravity=(0, 0, -g))
    sc.add_wall(WallPlane(origin=[0, 0, 0], normal=[0, 0, 1]), material=MAT, name="floor")
    if lid_speed is not None:
        sc.add_wall(WallPlane(origin=[0, 0, 4 * R], normal=[0, 0, -1]), material=MAT,
                    motion=td.geometry.MotionLinear([0, 0, -lid_speed]), name="lid")
    sc.add_particles(positions=[[5e-4, 5e-4, R]], radii=R, material=MAT)
    sc.add_particles(positions=[[5e-4, 5e-4, 3 * R]], radii=R, material=upper)
    return td.Simulation(sc, td.models.hertz_mindlin())


def test_a_pair_squeezed_by_a_moving_lid_names_the_lid_and_the_gap():
    # a rigid lid moving down onto two stacked steel spheres: the overlaps grow with the lid's travel
    # whatever the stiffness. Same material throughout, so under one force the pair's overlap (effective
    # radius R/2) is 2^(1/3) = 1.26 x a wall's (R): the pair passes 0.25 R first and that guard fires,
    # with a cause naming the moving lid (the jam of a grain under a recoater), not the cohesion or dt
    sim = _stack(MAT, lid_speed=1.0)
    with pytest.raises(RunGuardError) as ei:
        # quasi-static, travel = 2 delta_wall + delta_pair = 3.26 delta_wall: the pair reaches 0.25 R after
        # 0.65 R of travel, a wall after 0.82 R; the pair's ratio is always the larger and the check tests
        # the pairs before the walls, so the pair fires whichever check first sees a limit passed
        sim.run(steps=int(1.0 * R / 1.0 / sim.dt))
    e = ei.value
    assert e.guard == "overlap" and e.quantity.startswith("overlap with particle"), e
    assert "moving wall 'lid'" in e.cause and "gap" in e.cause and "cohesion" not in e.cause, e.cause


def test_a_soft_sphere_on_a_stiff_one_on_the_floor_names_the_floor_and_the_load():
    # a soft sphere (E = 5 kPa) resting on a steel one on the floor under 1000 m/s^2: Hertz at rest gives
    # the pair (E* = E_soft / (1 - nu^2), effective radius R/2) 0.46 R, the steel-steel floor contact
    # (2 m g, E* = 1.15 GPa) 2e-4 R: the pair guard fires while the lower sphere touches the floor, which
    # does not move
    m = 4 / 3 * math.pi * R ** 3 * SOFT.density
    e_star = 1 / ((1 - SOFT.poisson_ratio ** 2) / SOFT.youngs_modulus + (1 - MAT.poisson_ratio ** 2)
                  / MAT.youngs_modulus)
    assert (3 * m * 1000 / (4 * e_star * math.sqrt(R / 2))) ** (2 / 3) / R > 0.4
    sim = _stack(SOFT, g=1000.0)
    with pytest.raises(RunGuardError) as ei:
        sim.run(steps=3000)
    e = ei.value
    assert e.guard == "overlap" and e.quantity in ("overlap with particle 0 / smaller radius",
                                                   "overlap with particle 1 / smaller radius"), e
    assert "wall 'floor'" in e.cause and "too soft" in e.cause and "moving" not in e.cause, e.cause
