"""Repairing a run left by a killed writer or cut short: :func:`repair` copies every completed frame into a
plain HDF5 file (a truncated file is salvaged from a zero-padded copy) and rewrites the XDMF sidecar.
"""
from __future__ import annotations

import os

import h5py
import numpy as np

from .base import _LIBVER, _VEC_FIELDS, _remove
from .reader import RunFileError, _check_run, _open_h5, _reason, _truncation


def repair(path, out=None, *, backup: bool = True, report: dict | None = None) -> str:
    """Rewrite a run left by a killed writer into a plain HDF5 file that any tool opens.

    Copies every completed frame (``/particles/all/n_frames``) and drops partial ones. ``out``: the new
    file (default: replace ``path``, keeping the original as ``path + '.bak'`` when ``backup``).
    Also rewrites the XDMF sidecar. Returns the path of the repaired file.

    A truncated file (its tail lost: a copy cut short, a full disk) is salvaged: a zero-padded copy is
    opened and the frames that read back complete and valid (ids sorted, radii finite and positive) up to
    the first that does not are kept. Raises :class:`RunFileError` (one line) when nothing can be
    salvaged, or the file is not a taichidem run. ``report`` (a dict, optional) receives ``frames`` (kept),
    ``frames_in_file`` (the frame counter, None if unreadable) and ``salvaged`` (True for a truncated file).
    """
    path = os.fspath(path)
    target = os.fspath(out) if out is not None else path
    tmp = target + ".repair-tmp"
    padded = None
    try:
        src = _open_h5(path)
    except RunFileError as e:
        if ": truncated" not in str(e):
            raise
        padded = target + ".salvage-tmp"
        try:
            src = _open_padded(path, padded, str(e))
        except BaseException:
            _remove(padded)
            raise
    try:
        try:
            _check_run(src, path)
        except RunFileError as e:
            if padded is None:
                raise
            raise RunFileError(f"{path}: cannot salvage (truncated; the rest does not read: "
                               f"{str(e).split(': ', 1)[1]})") from None
        pa = src["particles/all"]
        lens = [pa[f"{k}/value"].shape[0] for k in ("position", "id", "radius", "count")]
        lens.append(pa["position/step"].shape[0])
        try:
            counter = int(pa["n_frames"][()])
        except (OSError, KeyError, RuntimeError):
            if padded is None:
                raise
            counter = None
        nf = min(lens + ([counter] if counter is not None else []))
        if padded is not None:
            nf = _valid_frames(src, nf)
            if nf == 0:
                raise RunFileError(f"{path}: cannot salvage: no frame reads back complete from the "
                                   f"{os.path.getsize(path)} B that are left (HDF5 keeps the frame index "
                                   f"near the end of the file); nothing written")
        coff = int(src["contacts/offset"][nf]) if "contacts" in src else 0
        with h5py.File(tmp, "w", libver=_LIBVER) as dst:
            for k, v in src.attrs.items():
                dst.attrs[k] = v
            _copy_group(src, dst, nf, coff)
            dst["particles/all/n_frames"][()] = nf
    except RunFileError:
        _remove(tmp)
        raise
    except (OSError, KeyError, ValueError, RuntimeError) as e:
        _remove(tmp)
        what = "cannot salvage" if padded is not None else "cannot repair"
        raise RunFileError(f"{path}: {what} ({_reason(e)})") from None
    finally:
        src.close()
        if padded is not None:
            _remove(padded)
    if out is None and backup:
        os.replace(path, path + ".bak")
    os.replace(tmp, target)
    from ..xdmf import write_xdmf
    write_xdmf(target)
    if report is not None:
        report.update(frames=nf, frames_in_file=counter, salvaged=padded is not None)
    return target

def _open_padded(path, padded, why):
    """A copy of the truncated ``path`` extended with zeros to its stored end of file, opened for reading."""
    import shutil
    tr = _truncation(path)
    shutil.copyfile(path, padded)
    with open(padded, "r+b") as fh:
        fh.truncate(tr[0])
    try:
        return _open_h5(padded)
    except RunFileError as e:
        raise RunFileError(f"{path}: cannot salvage ({why.split(': ', 1)[1]}; the rest does not open: "
                           f"{str(e).split(': ', 1)[1]})") from None


def _valid_frames(src, nf) -> int:
    """Number of leading frames of ``src`` that read back complete and consistent (a salvaged file)."""
    pa = src["particles/all"]
    names = [f"{k}/value" for k in _VEC_FIELDS if f"{k}/value" in pa] + ["material/value"]
    last = None
    for k in range(nf):
        try:
            n = int(pa["count/value"][k])
            C = pa["id/value"].shape[1]
            ids = pa["id/value"][k]
            rad = pa["radius/value"][k]
            for name in names:
                pa[name][k]
            st = int(pa["position/step"][k])
            float(pa["position/time"][k])
            if "contacts" in src:
                src["contacts/offset"][k + 1]
        except (OSError, KeyError, RuntimeError, ValueError):
            return k
        ok = (0 <= n <= C and np.all(ids[:n] >= 0) and np.all(np.diff(ids[:n]) > 0) and np.all(ids[n:] == -1)
              and np.all(np.isfinite(rad[:n])) and np.all(rad[:n] > 0) and (last is None or st > last))
        if not ok:
            return k
        last = st
    return nf


def _copy_group(src, dst, nf, coff):
    """Copy ``src`` into ``dst`` truncating frame-indexed datasets to ``nf`` frames (hard links kept)."""
    seen = {}

    def visit(name, obj):
        if isinstance(obj, h5py.Group):
            g = dst.require_group(name)
            for k, v in obj.attrs.items():
                g.attrs[k] = v
            return
        key = obj.id
        if key in seen:
            dst[name] = dst[seen[key]]
            return
        seen[key] = name
        data_len = None
        top = name.split("/")[0]
        if obj.maxshape and obj.maxshape[0] is None and obj.ndim >= 1:
            if top == "contacts":
                data_len = nf + 1 if name.endswith("offset") else coff
            elif name.startswith("particles/removed") or name.startswith("particles/all/by_id"):
                data_len = obj.shape[0]
            else:
                data_len = min(nf, obj.shape[0])
        kw = {}
        if obj.chunks is not None:
            kw = dict(chunks=obj.chunks, maxshape=obj.maxshape, compression=obj.compression,
                      compression_opts=obj.compression_opts, shuffle=obj.shuffle)
        if obj.fillvalue is not None and obj.dtype.kind in "fiu":
            kw["fillvalue"] = obj.fillvalue
        if data_len is not None:
            shape = (data_len,) + obj.shape[1:]
            d = dst.create_dataset(name, shape=shape, dtype=obj.dtype, **kw)
            step = max(1, 64 if obj.ndim > 1 else 1 << 20)
            for a in range(0, data_len, step):
                b = min(data_len, a + step)
                d[a:b] = obj[a:b]
        else:
            d = dst.create_dataset(name, data=obj[()], dtype=obj.dtype, **({} if obj.shape == () else kw))
        for k, v in obj.attrs.items():
            d.attrs[k] = v

    def walk(g, prefix):
        for k in g:
            obj = g[k]
            name = f"{prefix}{k}"
            visit(name, obj)
            if isinstance(obj, h5py.Group):
                walk(obj, name + "/")

    walk(src, "")
