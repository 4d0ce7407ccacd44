"""VTK XML exports for OVITO and ParaView: PolyData (``.vtp``) per frame and a ``.pvd`` time series.

Particles are written as points with Verts cells and point data ``radius`` [m], ``id``, ``material``
(index into the run's material list), ``mass`` [kg] and, with LIGGGHTS's names, ``v`` velocity [m/s],
``omega`` angular velocity [rad/s], ``f`` force [N] (``tq`` torque [N m] where the run has it).
OVITO's VTK importer maps these names to its standard properties Radius, Particle Identifier, Mass,
Velocity, Angular Velocity, Force and Torque. The data arrays are *inline binary, uncompressed*
(``format="binary"``: base64 of a UInt64 byte count followed by the little-endian values), the variant
both OVITO and VTK/ParaView read (OVITO does not read raw appended data). Walls go to separate ``.vtp``
files (triangles in the world frame of that frame). No dependency on the ``vtk`` package.
"""
from __future__ import annotations

import base64
import os
from xml.sax.saxutils import quoteattr

import numpy as np

__all__ = ["write_vtp", "export_vtp", "write_pvd"]

_VTK_TYPES = {np.dtype(np.float32): "Float32", np.dtype(np.float64): "Float64", np.dtype(np.int32): "Int32",
              np.dtype(np.int64): "Int64", np.dtype(np.uint8): "UInt8"}


def write_vtp(path, points, *, point_data=None, polys=None, verts=True) -> str:
    """Write one PolyData file. ``points`` (N, 3) [m]; ``point_data`` {name: (N,) or (N, k) array};
    ``polys`` (T, 3) triangle indices (walls); ``verts`` add one vertex cell per point (particles)."""
    path = os.fspath(path)
    pts = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    n = len(pts)
    arrays = []   # (section, xml attributes, data)
    arrays.append(("Points", 'Name="Points" NumberOfComponents="3"', pts))
    for name, a in (point_data or {}).items():
        a = np.asarray(a)
        if a.dtype == bool:
            a = a.astype(np.uint8)
        if a.dtype not in _VTK_TYPES:
            a = a.astype(np.float64 if a.dtype.kind == "f" else np.int64)
        nc = 1 if a.ndim == 1 else a.shape[1]
        arrays.append(("PointData", f'Name={quoteattr(name)} NumberOfComponents="{nc}"', np.ascontiguousarray(a)))
    nv = n if verts else 0
    if verts:
        arrays.append(("Verts", 'Name="connectivity"', np.arange(n, dtype=np.int64)))
        arrays.append(("Verts", 'Name="offsets"', np.arange(1, n + 1, dtype=np.int64)))
    tri = np.zeros((0, 3), np.int64) if polys is None else np.asarray(polys, np.int64).reshape(-1, 3)
    if len(tri):
        arrays.append(("Polys", 'Name="connectivity"', tri.ravel()))
        arrays.append(("Polys", 'Name="offsets"', 3 * np.arange(1, len(tri) + 1, dtype=np.int64)))
    sections = {}
    for sec, attrs, data in arrays:
        t = _VTK_TYPES[data.dtype]
        raw = data.tobytes()
        # uncompressed inline binary: one base64 stream of (UInt64 byte count, data)
        b64 = base64.b64encode(np.uint64(len(raw)).tobytes() + raw).decode("ascii")
        sections.setdefault(sec, []).append(f'<DataArray type="{t}" {attrs} format="binary">{b64}</DataArray>')
    head = ['<?xml version="1.0"?>',
            '<VTKFile type="PolyData" version="1.0" byte_order="LittleEndian" header_type="UInt64">',
            "<PolyData>",
            f'<Piece NumberOfPoints="{n}" NumberOfVerts="{nv}" NumberOfLines="0" NumberOfStrips="0" '
            f'NumberOfPolys="{len(tri)}">']
    pd = sections.get("PointData", [])
    head.append('<PointData Scalars="radius">' if any('"radius"' in s for s in pd) else "<PointData>")
    head += pd + ["</PointData>", "<Points>"] + sections["Points"] + ["</Points>"]
    for sec in ("Verts", "Polys"):
        if sec in sections:
            head += [f"<{sec}>"] + sections[sec] + [f"</{sec}>"]
    head += ["</Piece>", "</PolyData>", "</VTKFile>", ""]
    if np.little_endian is False:  # pragma: no cover
        raise RuntimeError("write_vtp: big-endian hosts are not supported")
    d = os.path.dirname(os.path.abspath(path))
    os.makedirs(d, exist_ok=True)
    tmp = path + ".tmp"
    with open(tmp, "w", encoding="utf-8") as fh:
        fh.write("\n".join(head))
    os.replace(tmp, path)
    return path


# run field -> VTK array name; the short names are LIGGGHTS's (``dump custom/vtk``), which OVITO maps
# to its standard properties Velocity, Angular Velocity, Force, Torque and Mass
_VTK_NAMES = {"velocity": "v", "angular_velocity": "omega", "force": "f", "torque": "tq", "mass": "mass"}


def _particle_data(snap):
    pd = {"radius": np.asarray(snap["radius"], np.float64), "id": np.asarray(snap["id"], np.int64),
          "material": np.asarray(snap["material"], np.int32)}
    for k, name in _VTK_NAMES.items():
        if k in snap:
            pd[name] = np.asarray(snap[k], np.float64)
    return pd


def write_pvd(path, entries) -> str:
    """Write a ParaView collection: ``entries`` = [(time [s], file, part), ...] (files relative to it)."""
    lines = ['<?xml version="1.0"?>', '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">',
             "<Collection>"]
    for t, fname, part in entries:
        lines.append(f'<DataSet timestep="{float(t)!r}" group="" part="{int(part)}" file={quoteattr(fname)}/>')
    lines += ["</Collection>", "</VTKFile>", ""]
    with open(path, "w") as fh:
        fh.write("\n".join(lines))
    return path


def export_vtp(source, path, *, frames=None, walls: bool = True, prefix: str = "particles") -> list[str]:
    """Export a run (from :func:`~taichidem.io.open_run`, or a path to one) or a single snapshot dict.

    A snapshot goes to the ``.vtp`` file ``path``. A run goes to the directory ``path``: one
    ``particles_<k>.vtp`` per frame (``frames``: indices, default all), ``wall_<name>_<k>.vtp`` per wall
    and frame, and the time series ``particles.pvd``, ``walls.pvd`` (every wall, one part each: for
    ParaView) and ``wall_<name>.pvd`` (one wall: for OVITO). Returns the paths written.
    """
    if isinstance(source, dict):
        return [write_vtp(path, source["position"], point_data=_particle_data(source))]
    from .hdf5 import Run, open_run
    run = source if isinstance(source, Run) else open_run(source)
    out = os.fspath(path)
    os.makedirs(out, exist_ok=True)
    written, pent, went = [], [], []
    ks = range(run.n_frames) if frames is None else [run._index(k) for k in frames]
    for k in ks:
        fr = run.frame(k)
        name = f"{prefix}_{k:06d}.vtp"
        written.append(write_vtp(os.path.join(out, name), fr["position"], point_data=_particle_data(fr)))
        pent.append((fr["time"], name, 0))
        if walls:
            for wi, w in enumerate(run.walls):
                if len(w.vertices) == 0:
                    continue
                wn = f"wall_{w.name}_{k:06d}.vtp"
                written.append(write_vtp(os.path.join(out, wn), w.world_vertices(k), polys=w.faces, verts=False))
                went.append((fr["time"], wn, wi))
    written.append(write_pvd(os.path.join(out, f"{prefix}.pvd"), pent))
    if went:
        # all walls in one collection (ParaView shows the parts as blocks) and one series per wall (OVITO
        # reads every DataSet entry of a collection as a frame, parts included)
        written.append(write_pvd(os.path.join(out, "walls.pvd"), went))
        for wi in sorted({e[2] for e in went}):
            mine = [(t, f, 0) for t, f, part in went if part == wi]
            written.append(write_pvd(os.path.join(out, f"wall_{run.walls[wi].name}.pvd"), mine))
    return written
