"""LIGGGHTS-style text dumps (``dump custom``), read by OVITO and LIGGGHTS post-processing tools.

Each frame::

    ITEM: TIMESTEP
    <step>
    ITEM: NUMBER OF ATOMS
    <n>
    ITEM: BOX BOUNDS pp pp ff
    xlo xhi
    ylo yhi
    zlo zhi
    ITEM: ATOMS id type x y z vx vy vz fx fy fz omegax omegay omegaz radius

``type`` is the material index + 1 (LIGGGHTS atom types start at 1); SI units: position and radius [m],
velocity ``v*`` [m/s], force ``f*`` [N], angular velocity ``omega*`` [rad/s]. These are LIGGGHTS's column
names, which OVITO's LAMMPS dump reader maps to its standard properties (Particle Identifier, Particle
Type, Position, Velocity, Force, Angular Velocity, Radius) without a column mapping dialog. A column
group whose field the frame does not have (a run written without forces) is left out.
"""
from __future__ import annotations

import os

import numpy as np

__all__ = ["write_dump", "export_dump"]


_COLUMNS = (("velocity", "vx vy vz"), ("force", "fx fy fz"), ("angular_velocity", "omegax omegay omegaz"))


def write_dump(fh_or_path, snap, *, bounds=None, periodic=(False, False, False), append: bool = False):
    """Write one frame of ``snap`` (a snapshot or ``Run.frame`` dict) to a file or open text handle.
    ``bounds``: (lo, hi) [m] (default: the particles' bounding box)."""
    x = np.asarray(snap["position"], float).reshape(-1, 3)
    if bounds is None:
        lo, hi = (x.min(0), x.max(0)) if len(x) else (np.zeros(3), np.ones(3))
    else:
        lo, hi = np.asarray(bounds[0], float), np.asarray(bounds[1], float)
    flags = " ".join("pp" if p else "ff" for p in periodic)
    names, cols = ["id", "type", "x", "y", "z"], [np.asarray(snap["id"]), np.asarray(snap["material"]) + 1, x]
    for field, cnames in _COLUMNS:
        if field in snap:
            names += cnames.split()
            cols.append(np.asarray(snap[field], float).reshape(-1, 3))
    names.append("radius")
    cols.append(np.asarray(snap["radius"], float))
    head = (f"ITEM: TIMESTEP\n{int(snap['step'])}\nITEM: NUMBER OF ATOMS\n{len(x)}\nITEM: BOX BOUNDS {flags}\n"
            + "".join(f"{lo[a]:.9e} {hi[a]:.9e}\n" for a in range(3))
            + "ITEM: ATOMS " + " ".join(names) + "\n")
    table = np.column_stack(cols)
    own = not hasattr(fh_or_path, "write")
    fh = open(fh_or_path, "a" if append else "w") if own else fh_or_path
    try:
        fh.write(head)
        np.savetxt(fh, table, fmt=["%d", "%d"] + ["%.9e"] * (len(names) - 2))
    finally:
        if own:
            fh.close()


def export_dump(source, out, *, frames=None, single_file: bool = False) -> list[str]:
    """Dump a run (``Run`` or path) to directory ``out``: ``dump_<step>.liggghts`` per frame, or one
    multi-frame ``dump.liggghts`` with ``single_file=True``. Returns the paths written."""
    from .hdf5 import Run, open_run
    run = source if isinstance(source, Run) else open_run(source)
    out = os.fspath(out)
    os.makedirs(out, exist_ok=True)
    ks = range(run.n_frames) if frames is None else [run._index(k) for k in frames]
    written = []
    if single_file:
        p = os.path.join(out, "dump.liggghts")
        with open(p, "w") as fh:
            for k in ks:
                write_dump(fh, run.frame(k), bounds=run.bounds, periodic=run.periodic)
        return [p]
    for k in ks:
        fr = run.frame(k)
        p = os.path.join(out, f"dump_{fr['step']:09d}.liggghts")
        write_dump(p, fr, bounds=run.bounds, periodic=run.periodic)
        written.append(p)
    return written
