"""XDMF (version 2) sidecar for run files, so that ParaView (Xdmf reader) opens a run directly.

The sidecar is a temporal collection; each time is a spatial collection of a ``particles`` grid
(Polyvertex topology with ``count[k]`` points; point data velocity, angular_velocity, force, radius,
id, material) and one Triangle grid per wall (world-frame vertices of that frame for moving walls,
the static mesh otherwise). The data stay in the HDF5 file (hyperslabs of frame k).
"""
from __future__ import annotations

import os
from xml.sax.saxutils import quoteattr

import h5py
import numpy as np

__all__ = ["write_xdmf", "xdmf_path"]


def xdmf_path(h5_path) -> str:
    """``run.h5`` -> ``run.h5.xdmf``."""
    return os.fspath(h5_path) + ".xdmf"


def _num(dtype):
    dt = np.dtype(dtype)
    kind = "Float" if dt.kind == "f" else ("UInt" if dt.kind == "u" else "Int")
    return f'NumberType="{kind}" Precision="{dt.itemsize}"'


def _slab(h5name, ds_path, shape, dtype, k, n, comps):
    """Hyperslab of frame k, rows 0..n-1 of a (F, C[, comps]) dataset."""
    F, C = shape[0], shape[1]
    if comps:
        start, stride, count, full, dims = f"{k} 0 0", "1 1 1", f"1 {n} {comps}", f"{F} {C} {comps}", f"{n} {comps}"
        rank = 3
    else:
        start, stride, count, full, dims = f"{k} 0", "1 1", f"1 {n}", f"{F} {C}", f"{n}"
        rank = 2
    return (f'<DataItem ItemType="HyperSlab" Dimensions="{dims}" Type="HyperSlab">'
            f'<DataItem Dimensions="3 {rank}" Format="XML">{start} {stride} {count}</DataItem>'
            f'<DataItem Dimensions="{full}" {_num(dtype)} Format="HDF">{h5name}:{ds_path}</DataItem>'
            f'</DataItem>')


def write_xdmf(h5_path, out=None) -> str:
    """Write the XDMF sidecar of a run file (default ``<h5_path>.xdmf``) and return its path."""
    h5_path = os.fspath(h5_path)
    out = out or xdmf_path(h5_path)
    rel = os.path.relpath(os.path.abspath(h5_path), os.path.dirname(os.path.abspath(out)))
    try:
        f = h5py.File(h5_path, "r")
    except OSError:
        f = h5py.File(h5_path, "r", swmr=True)
    lines = ['<?xml version="1.0" ?>', '<!DOCTYPE Xdmf SYSTEM "Xdmf.dtd" []>',
             '<Xdmf Version="2.0" xmlns:xi="http://www.w3.org/2001/XInclude">', "<Domain>",
             '<Grid Name="run" GridType="Collection" CollectionType="Temporal">']
    with f:
        pa = f["particles/all"]
        nf = int(pa["n_frames"][()])
        nf = min(nf, pa["count/value"].shape[0], pa["position/value"].shape[0])
        counts = pa["count/value"][:nf]
        times = pa["position/time"][:nf]
        pos = pa["position/value"]
        vec = [k for k in ("velocity", "angular_velocity", "force", "torque") if f"{k}/value" in pa]
        sca = ["radius", "id", "material"]
        walls = []
        for name in f["walls"]:
            g = f["walls"][name]
            if len(g["vertices"]) == 0:
                continue
            walls.append((name, g, "world_vertices" in g))
        for k in range(nf):
            n = int(counts[k])
            lines.append(f'<Grid Name="frame{k}" GridType="Collection" CollectionType="Spatial">')
            lines.append(f'<Time Value="{float(times[k])!r}"/>')
            lines.append('<Grid Name="particles" GridType="Uniform">')
            lines.append(f'<Topology TopologyType="Polyvertex" NumberOfElements="{n}" NodesPerElement="1"/>')
            lines.append('<Geometry GeometryType="XYZ">'
                         + _slab(rel, "/particles/all/position/value", pos.shape, pos.dtype, k, n, 3) + "</Geometry>")
            for name in vec:
                ds = pa[f"{name}/value"]
                lines.append(f'<Attribute Name="{name}" AttributeType="Vector" Center="Node">'
                             + _slab(rel, f"/particles/all/{name}/value", ds.shape, ds.dtype, k, n, 3) + "</Attribute>")
            for name in sca:
                ds = pa[f"{name}/value"]
                lines.append(f'<Attribute Name="{name}" AttributeType="Scalar" Center="Node">'
                             + _slab(rel, f"/particles/all/{name}/value", ds.shape, ds.dtype, k, n, 0) + "</Attribute>")
            lines.append("</Grid>")
            for name, g, moving in walls:
                T = g["faces"].shape[0]
                V = g["vertices"].shape[0]
                base = f"/walls/{name}"
                lines.append(f'<Grid Name={quoteattr("wall_" + name)} GridType="Uniform">')
                lines.append(f'<Topology TopologyType="Triangle" NumberOfElements="{T}">'
                             f'<DataItem Dimensions="{T} 3" {_num(g["faces"].dtype)} Format="HDF">'
                             f'{rel}:{base}/faces</DataItem></Topology>')
                if moving and g["world_vertices/value"].shape[0] > k:
                    ds = g["world_vertices/value"]
                    geo = _slab(rel, f"{base}/world_vertices/value", ds.shape, ds.dtype, k, V, 3)
                else:
                    geo = (f'<DataItem Dimensions="{V} 3" {_num(g["vertices"].dtype)} Format="HDF">'
                           f'{rel}:{base}/vertices</DataItem>')
                lines.append(f'<Geometry GeometryType="XYZ">{geo}</Geometry>')
                lines.append("</Grid>")
            lines.append("</Grid>")
    lines += ["</Grid>", "</Domain>", "</Xdmf>", ""]
    tmp = out + ".tmp"
    with open(tmp, "w") as fh:
        fh.write("\n".join(lines))
    os.replace(tmp, out)
    return out
