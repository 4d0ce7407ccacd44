"""HDF5 run files in an H5MD-style layout: :class:`WriterHDF5` (an operation) and :func:`open_run` (reader).

Layout (``F`` frames, ``C`` particle slots; SI units everywhere)::

    /h5md                      attrs version=[1, 1], creator="taichidem", creator_version
    /particles/all/
        box/edges              (2, 3) [m] lo and hi of the scene bounds; attrs dimension=3, boundary
        position/value         (F, C, 3) float32 (or float64) [m]
        position/step          (F,) int64      (velocity/..., force/... hard-link the same step/time)
        position/time          (F,) float64 [s]
        velocity/value         (F, C, 3) [m/s]
        angular_velocity/value (F, C, 3) [rad/s]
        force/value            (F, C, 3) [N]
        (torque/value          (F, C, 3) [N m], only when fields includes "torque")
        radius/value           (F, C) [m]
        id/value               (F, C) int64, -1 in unused slots
        material/value         (F, C) int32, -1 in unused slots
        count/value            (F,) int32: number of valid rows of frame k (rows 0..count-1, sorted by id)
        by_id/{radius, mass, material, fixed}   (max_id + 1,) static per-particle data indexed by id,
                               written once when an id first appears (NaN / -1 for ids never seen)
        n_frames               () int64: completed frames, written last in every frame
    /particles/removed/{id, step, time, position}   one row per particle removed by the engine
    /contacts/                 (only with contacts=True) concatenated over frames:
        offset (F+1,) int64; pairs (M, 2) int64 particle *ids*; overlap (M,) [m]; normal (M, 3);
        normal_force (M,) [N]; tangential_force (M, 3) [N]; touching (M,) bool; bond (M,) bool
    /observables/<name>/{value, step, time}   kinetic_energy [J], n_particles, n_removed, extra callables
    /observables/walls/<wall>/{force [N], torque [N m], position [m] (pose t), orientation (pose R)}/value
    /walls/<wall>/             attrs material, kind, moving; vertices (V, 3) body frame [m], faces (T, 3)
                               world_vertices/value (F, V, 3) [m] (moving walls only)
                               (a wall taken out during the run has NaN poses and zero force from then
                               on; one put in during the run, ``Simulation.add_wall``, is recorded as
                               moving from the first frame after it went in, with attrs added_step and
                               added_time [s], NaN poses and world vertices and zero force before)
    /parameters/               json (sim.parameters()), versions (json), config (json, if given);
                               attrs git_revision, seed

Variable particle counts: the particle axis has fixed capacity ``C`` (``sim.capacity``, grown if ever
exceeded); frame k holds ``count[k]`` valid rows, the rest is padded with NaN (floats) and -1 (ints).
Particles keep their id across frames, so they can be followed (:meth:`Run.trajectory`).

Crash safety: the file is written in HDF5 SWMR mode (format of HDF5 1.10) and flushed after every
frame, so a killed run leaves every completed frame readable: :func:`open_run` opens it (through
SWMR read), and ``taichidem repair run.h5`` rewrites it into a plain file any HDF5 tool opens.
Unreadable files fail at once with a one-line :class:`RunFileError` (truncated, not HDF5, not a run,
corrupt); a full disk stops the writer with a one-line :class:`OutputError`, the file closed with its
complete frames (see ``docs/reliability.md``).

The package's modules: :mod:`~taichidem.io.hdf5.writer` (:class:`WriterHDF5`),
:mod:`~taichidem.io.hdf5.reader` (:func:`open_run`, :class:`Run`, :class:`WallTrack`,
:class:`RunFileError`), :mod:`~taichidem.io.hdf5.recovery` (:func:`repair`) and
:mod:`~taichidem.io.hdf5.base` (what they share: :class:`OutputError`, :func:`versions`, :func:`to_json`);
every name is imported from ``taichidem.io.hdf5`` (or ``taichidem.io``).
"""
from __future__ import annotations

from .base import OutputError, git_revision, to_json, versions
from .reader import SWMR_READ_ATTEMPTS, SWMR_WAIT, Run, RunFileError, WallTrack, open_run
from .recovery import repair
from .writer import WriterHDF5

__all__ = ["WriterHDF5", "open_run", "Run", "WallTrack", "repair", "RunFileError", "OutputError", "versions", "git_revision", "to_json"]
