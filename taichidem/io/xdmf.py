"""XDMF 3 sidecar of a run file, so that ParaView opens a run directly (File > Open ``run.h5.xdmf``).

The sidecar is a temporal collection; each time is a spatial collection of a ``particles`` grid
(Polyvertex topology with ``count[k]`` points; point data ``velocity`` [m/s], ``angular_velocity``
[rad/s], ``force`` [N], ``torque`` [N m] where the run has it, ``radius`` [m], ``id``, ``material``) and
one Triangle grid ``wall_<name>`` per wall (world-frame vertices [m] of that frame for moving walls, the
static mesh otherwise). Frames with no particle have no ``particles`` grid.

Every data item is a plain HDF5 dataset of exactly the grid's size: ParaView's default XDMF reader
(Xdmf3ReaderS, XDMF 3) shows no point of a ``HyperSlab`` data item, and its legacy XDMF 2 reader and
meshio read plain items only. The frame-``k`` rows of the run's ``(frames, capacity, ...)`` arrays are
therefore exposed as HDF5 *virtual datasets* (HDF5 1.10+) in a small companion file
``<run>.h5.xdmf.h5``: ``/frames/<k>/<field>`` maps the first ``count[k]`` rows of frame ``k`` of the
run file, so no particle datum is copied, and the run file itself is only read. The three files
(``run.h5``, ``run.h5.xdmf``, ``run.h5.xdmf.h5``) must stay in one directory (the virtual datasets name
the run file by its path relative to the companion file).
"""
from __future__ import annotations

import os
from xml.sax.saxutils import quoteattr

import h5py
import numpy as np

__all__ = ["write_xdmf", "xdmf_path", "frames_path"]

_VECTORS = ("velocity", "angular_velocity", "force", "torque")
_SCALARS = ("radius", "id", "material")


def xdmf_path(h5_path) -> str:
    """``run.h5`` -> ``run.h5.xdmf``."""
    return os.fspath(h5_path) + ".xdmf"


def frames_path(xdmf) -> str:
    """``run.h5.xdmf`` -> ``run.h5.xdmf.h5``, the companion file of per-frame virtual datasets."""
    return os.fspath(xdmf) + ".h5"


def _num(dtype):
    dt = np.dtype(dtype)
    kind = "Float" if dt.kind == "f" else ("UInt" if dt.kind == "u" else "Int")
    return f'NumberType="{kind}" Precision="{dt.itemsize}"'


def _item(h5name, ds_path, shape, dtype):
    dims = " ".join(str(int(s)) for s in shape)
    return f'<DataItem Dimensions="{dims}" {_num(dtype)} Format="HDF">{h5name}:{ds_path}</DataItem>'


def _virtual(group, name, shape, dtype, src_file, src_name, src_shape, start, count):
    """Virtual dataset ``group[name]`` of ``shape``: the hyperslab ``start``/``count`` of dataset
    ``src_name`` (shape ``src_shape``) in file ``src_file`` ("." = this file). HDF5's low-level calls:
    h5py's VirtualLayout costs about 2 ms of Python per dataset, this about 0.1 ms."""
    vspace = h5py.h5s.create_simple(tuple(int(s) for s in shape))
    sspace = h5py.h5s.create_simple(tuple(int(s) for s in src_shape))
    sspace.select_hyperslab(tuple(int(s) for s in start), tuple(int(c) for c in count))
    dcpl = h5py.h5p.create(h5py.h5p.DATASET_CREATE)
    dcpl.set_virtual(vspace, src_file.encode(), src_name.encode(), sspace)
    h5py.h5d.create(group.id, name.encode(), h5py.h5t.py_create(np.dtype(dtype)), vspace, dcpl=dcpl).close()


class _Src:
    """Name, shape and type of a (F, C[, 3]) run dataset, read once."""
    def __init__(self, ds):
        self.name, self.shape, self.dtype = ds.name, tuple(ds.shape), ds.dtype


def _frame_view(group, name, src_file, src, k, n):
    """Virtual dataset ``group[name]``: rows 0..n-1 of frame k of ``src`` (a :class:`_Src`)."""
    tail = src.shape[2:]
    shape = (n,) + tail
    _virtual(group, name, shape, src.dtype, src_file, src.name, src.shape, (k, 0) + (0,) * len(tail), (1, n) + tail)
    return shape


def _open_run(h5_path):
    try:
        return h5py.File(h5_path, "r")
    except OSError:
        return h5py.File(h5_path, "r", swmr=True)


def write_xdmf(h5_path, out=None) -> str:
    """Write the XDMF sidecar of a run file (default ``<h5_path>.xdmf``) and its companion file of
    per-frame virtual datasets (``<out>.h5``, about 6 kB per frame); return the sidecar's path. Both are
    written to temporary names and renamed, so a reader never sees half a sidecar; the run file is only
    read. Raises ``OSError`` (the temporary files removed) when they cannot be written."""
    h5_path = os.fspath(h5_path)
    out = os.fspath(out or xdmf_path(h5_path))
    out_dir = os.path.dirname(os.path.abspath(out))
    rel = os.path.relpath(os.path.abspath(h5_path), out_dir)
    side = frames_path(out)
    side_rel = os.path.basename(side)
    side_tmp = side + ".tmp"
    lines = ['<?xml version="1.0" ?>',
             '<Xdmf Version="3.0" xmlns:xi="http://www.w3.org/2001/XInclude">', "<Domain>",
             '<Grid Name="run" GridType="Collection" CollectionType="Temporal">']
    try:
        _write(h5_path, rel, side_tmp, side_rel, out, lines)
    except BaseException:
        for p in (side_tmp, out + ".tmp"):
            if os.path.exists(p):
                os.remove(p)
        raise
    os.replace(side_tmp, side)
    os.replace(out + ".tmp", out)
    return out


def _write(h5_path, rel, side_tmp, side_rel, out, lines):
    # the companion is built in memory and written as one image with Python's file I/O: a full disk
    # then raises OSError (ENOSPC) here, and libhdf5 never has to flush metadata it cannot write
    with _open_run(h5_path) as f, h5py.File(side_tmp, "w", driver="core", backing_store=False) as v:
        pa = f["particles/all"]
        nf = int(pa["n_frames"][()])
        nf = min(nf, pa["count/value"].shape[0], pa["position/value"].shape[0])
        counts = pa["count/value"][:nf]
        times = pa["position/time"][:nf]
        fields = [("position", None)] + [(k, "Vector") for k in _VECTORS if f"{k}/value" in pa] \
            + [(k, "Scalar") for k in _SCALARS if f"{k}/value" in pa]
        walls = []
        for name in f["walls"]:
            g = f["walls"][name]
            if len(g["vertices"]) == 0:
                continue
            walls.append((name, g, "world_vertices" in g))
        srcs = [(name, _Src(pa[f"{name}/value"])) for name, _ in fields]      # looked up once
        wsrc = {name: _Src(g["world_vertices/value"]) for name, g, moving in walls if moving}
        wmeta = {name: (_Src(g["faces"]), _Src(g["vertices"])) for name, g, _ in walls}
        v.attrs["run_file"] = rel
        # vertex connectivity 0..C-1: without it Xdmf3 builds Polyvertex grids with points but no cells
        # (nothing to render); frame k uses its first count[k] entries
        cap = int(max(pa["position/value"].shape[1], 1))
        conn = v.create_dataset("connectivity", data=np.arange(cap, dtype=np.int64))
        for k in range(nf):
            n = int(counts[k])
            lines.append(f'<Grid Name="frame{k}" GridType="Collection" CollectionType="Spatial">')
            wg = None
            lines.append(f'<Time Value="{float(times[k])!r}"/>')
            fg = v.create_group(f"frames/{k}")
            if n > 0:
                items = {}
                for name, src in srcs:
                    if src.shape[0] <= k:
                        continue
                    shape = _frame_view(fg, name, rel, src, k, n)
                    items[name] = _item(side_rel, f"/frames/{k}/{name}", shape, src.dtype)
                lines.append('<Grid Name="particles" GridType="Uniform">')
                _virtual(fg, "connectivity", (n,), conn.dtype, ".", conn.name, conn.shape, (0,), (n,))
                lines.append(f'<Topology TopologyType="Polyvertex" NumberOfElements="{n}" NodesPerElement="1">'
                             + _item(side_rel, f"/frames/{k}/connectivity", (n,), conn.dtype) + "</Topology>")
                lines.append(f'<Geometry GeometryType="XYZ">{items["position"]}</Geometry>')
                for name, kind in fields[1:]:
                    if name in items:
                        lines.append(f'<Attribute Name="{name}" AttributeType="{kind}" Center="Node">'
                                     f'{items[name]}</Attribute>')
                lines.append("</Grid>")
            for name, g, moving in walls:
                faces, verts = wmeta[name]
                base = f"/walls/{name}"
                lines.append(f'<Grid Name={quoteattr("wall_" + name)} GridType="Uniform">')
                lines.append(f'<Topology TopologyType="Triangle" NumberOfElements="{faces.shape[0]}">'
                             + _item(rel, f"{base}/faces", faces.shape, faces.dtype) + "</Topology>")
                if moving and wsrc[name].shape[0] > k:
                    src = wsrc[name]
                    if wg is None:
                        wg = fg.create_group("walls")
                    shape = _frame_view(wg, name, rel, src, k, verts.shape[0])
                    geo = _item(side_rel, f"/frames/{k}/walls/{name}", shape, src.dtype)
                else:
                    geo = _item(rel, f"{base}/vertices", verts.shape, verts.dtype)
                lines.append(f'<Geometry GeometryType="XYZ">{geo}</Geometry>')
                lines.append("</Grid>")
            lines.append("</Grid>")
        v.flush()
        image = v.id.get_file_image()
    with open(side_tmp, "wb") as fh:
        fh.write(image)
    lines += ["</Grid>", "</Domain>", "</Xdmf>", ""]
    with open(out + ".tmp", "w", encoding="utf-8") as fh:
        fh.write("\n".join(lines))
