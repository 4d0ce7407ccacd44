"""Run guards: checks that stop a run that has gone wrong, and start-state checks before the first step.

A DEM run with too large a time step, with heavily overlapping spheres at the start or with a
stiffness too low for its cohesion does not fail by itself: the spheres gain energy, fly out of the
domain and are deleted, and the run ends normally. The guards below turn that into an error that says
what happened and why (LAMMPS and LIGGGHTS stop with "Lost atoms" for the same reason).

``dt`` (at construction): an explicit dt above the critical step min(T_R, t_c / 10) (Rayleigh time, Hertz
contact time at the impact speed) raises a ``ValueError`` (default ``"error"``; ``"warn"`` accepts it
with a :class:`RunGuardWarning`; :func:`dt_guard`).

Running guards (checked every ``Engine.pose_block`` steps, before every operation fires, and at the end of every
``Simulation.run``; one kernel launch over the particles and the neighbour list):

``nonfinite``  a NaN or Inf in a position or a velocity.
``speed``      a speed above ``speed_factor`` (10) times the scene's speed scale: the largest of the
               initial and inserted particle speeds, the wall surface speeds, sqrt(2 |g| H) over the
               domain height H, and 0.1 m/s (removed particles included: their last speed is kept).
``overlap``    a particle-particle overlap above ``overlap_limit`` (0.25) of the smaller radius, or a
               particle-wall overlap above that fraction of the particle's radius (analytic walls where
               the engine applies them; mesh walls over the particle's candidate triangles).
``lost``       a removed particle whose path since the last check crossed a wall (a plane, a face of a
               confining box, a solid box, a face of a mesh) instead of an open face of the domain.
               Removals through open faces are allowed and counted (``Simulation.guard_report()``).
``energy``     in a closed scene (no moving wall, no insertion, no body force, no cohesion, no gravity
               along a periodic axis, nothing removed, and no contact or mesh wall at the start, whose
               elastic energy the budget does not hold) the kinetic plus gravitational energy grew by
               more than ``energy_tolerance`` (0.1) of the reference energy (the initial kinetic energy
               plus the potential energy above the lowest corner of the domain) since the start. After a
               restore (``Simulation.restore``, ``taichidem run --resume``) the reference is the restored
               state's energy plus the elastic energy in its overlaps (:mod:`taichidem.guards.energy`).

Start-state checks (before any kernel runs, in numpy): overlaps above ``start_overlap`` (0.05) of the
smaller radius, coincident centres, and particles overlapping analytic or mesh walls by more than
that fraction of their radius or lying behind or inside them (:mod:`taichidem.guards.mesh`: inside a
closed mesh, behind an open one) (``start``: ``"error"``, ``"warn"``, ``"off"``
or ``"relax"``: push the offending particles apart, :func:`relax_start`).

Each guard is ``"error"`` (raise :class:`RunGuardError` / :class:`StartStateError`), ``"warn"``
(one :class:`RunGuardWarning` per guard) or ``"off"``.
"""
# the package's modules: settings (guard settings, errors, warnings), start (start-state checks and
# relaxation), mesh (numpy geometry of mesh walls), running (the running guards); every name below
# was importable from the single module taichidem.guards and still is
from .settings import (DEFAULT_GUARDS, MODES, RUNNING, RunGuardError, RunGuardWarning, StartStateError,
                       _fmt, dt_guard, log, parse_guards)
from .start import (RELAX_TARGET, _ids_text, _pairs_within, _pose0, _start_contacts, check_start, relax_start,
                    start_state, wall_gaps)
from .running import RunGuards, _k_scan

__all__ = ["RunGuardError", "RunGuardWarning", "StartStateError", "DEFAULT_GUARDS", "parse_guards",
           "check_start", "relax_start"]
