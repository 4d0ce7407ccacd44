"""Reading run files: :func:`open_run` and :class:`Run` (frames read lazily, trajectories, observables),
:class:`WallTrack`, and the checks that make an unreadable file fail at once with a one-line
:class:`RunFileError` (truncated, not HDF5, not a run, corrupt) instead of hanging in SWMR retries.
"""
from __future__ import annotations

import json
import os
import time as _time

import h5py
import numpy as np

from .base import _VEC_FIELDS


# ---------------------------------------------------------------------------------------------- reading
class RunFileError(OSError):
    """A file that cannot be read as a taichidem run (truncated, not HDF5, not a taichidem run file, or
    corrupt). ``str(e)`` is one line naming the file and what is wrong, e.g. ``"run.h5: truncated (stored
    end of file 1234567 B, actual 65536 B)"``. A subclass of ``OSError``."""


#: total time [s] the reader waits for a file that looks like a live SWMR writer's (a truncated tail that
#: is still growing, a file locked for writing); anything else fails at once
SWMR_WAIT = 5.0
#: metadata read attempts in SWMR read mode (HDF5's default is 100 with doubling sleeps between them: a
#: truncated or corrupt file then hangs every read for minutes)
SWMR_READ_ATTEMPTS = 24


def _superblock(path):
    """``(base_address, stored_eof)`` from the HDF5 superblock (searched at 0, 512, 1024, ...), ``(b, None)``
    when the superblock version is unknown, or None when the file has no HDF5 signature."""
    import struct
    with open(path, "rb") as fh:
        size = os.fstat(fh.fileno()).st_size
        off = 0
        while off + 8 <= size:
            fh.seek(off)
            head = fh.read(64)
            if head[:8] == b"\x89HDF\r\n\x1a\n":
                v = head[8]
                if v in (2, 3) and len(head) >= 12:
                    so = head[9]
                    fmt = {4: "<I", 8: "<Q"}.get(so)
                    if fmt is None or len(head) < 12 + 3 * so:
                        return off, None
                    base = struct.unpack(fmt, head[12:12 + so])[0]
                    eof = struct.unpack(fmt, head[12 + 2 * so:12 + 3 * so])[0]
                    return base, eof
                if v in (0, 1) and len(head) >= 16:
                    so = head[13]
                    fmt = {4: "<I", 8: "<Q"}.get(so)
                    p0 = 24 if v == 0 else 28
                    if fmt is None or len(head) < p0 + 3 * so:
                        return off, None
                    base = struct.unpack(fmt, head[p0:p0 + so])[0]
                    eof = struct.unpack(fmt, head[p0 + 2 * so:p0 + 3 * so])[0]
                    return base, eof
                return off, None
            off = 512 if off == 0 else off * 2
    return None


def _truncation(path):
    """``(stored_eof, actual)`` [B] if the file is shorter than its superblock says, else None; raises
    :class:`RunFileError` when it is not an HDF5 file at all."""
    size = os.path.getsize(path)
    sb = _superblock(path)
    if sb is None:
        raise RunFileError(f"{path}: not an HDF5 file ({'empty' if size == 0 else 'no HDF5 signature'})")
    base, eof = sb
    if eof is not None and base + eof > size:
        return base + eof, size
    return None


def _hdf5_lib():
    """ctypes handle of the libhdf5 that h5py loaded, or None."""
    import ctypes
    try:
        with open("/proc/self/maps") as fh:
            for line in fh:
                p = line.split()[-1]
                name = os.path.basename(p)
                if name.startswith("libhdf5") and not name.startswith("libhdf5_hl") and ".so" in name:
                    return ctypes.CDLL(p)
    except (OSError, IndexError):
        pass
    return None


def _open_swmr(path):
    """Open in SWMR read mode with a bounded number of metadata read attempts (where libhdf5 is reachable)."""
    import ctypes
    from h5py import h5f, h5p
    lib = _hdf5_lib()
    fn = getattr(lib, "H5Pset_metadata_read_attempts", None) if lib is not None else None
    if fn is None:
        return h5py.File(path, "r", swmr=True)
    fn.argtypes, fn.restype = [ctypes.c_int64, ctypes.c_uint], ctypes.c_int
    fapl = h5p.create(h5p.FILE_ACCESS)
    if fn(fapl.id, SWMR_READ_ATTEMPTS) < 0:
        return h5py.File(path, "r", swmr=True)
    fid = h5f.open(os.fsencode(path), h5f.ACC_RDONLY | h5f.ACC_SWMR_READ, fapl=fapl)
    return h5py.File(fid)


def _reason(e) -> str:
    """The useful part of an h5py error message (the bracketed HDF5 reason, if any)."""
    msg = e.args[0] if isinstance(e, BaseException) and e.args and isinstance(e.args[0], str) else str(e)
    if "(" in msg and msg.endswith(")"):
        msg = msg[msg.index("(") + 1:-1]
    return msg.strip() or type(e).__name__


def _open_h5(path):
    """Open a run file for reading: a plain open, or SWMR read for a file a writer holds or left (killed).
    Fails at once with a :class:`RunFileError` on truncated, foreign and corrupt files; waits (at most
    :data:`SWMR_WAIT` s in all) only while the file looks like one a live SWMR writer is extending."""
    path = os.fspath(path)
    if not os.path.exists(path):
        raise FileNotFoundError(2, "No such file or directory", path)
    if os.path.isdir(path):
        raise RunFileError(f"{path}: a directory, not a run file")
    deadline = _time.monotonic() + SWMR_WAIT
    while True:
        tr = _truncation(path)
        if tr is not None:
            # a live writer extends the file; a truncated copy or a dead writer's file stays as it is
            live = _time.time() - os.path.getmtime(path) < SWMR_WAIT
            if live and _time.monotonic() < deadline:
                _time.sleep(0.1)
                continue
            raise RunFileError(f"{path}: truncated (stored end of file {tr[0]} B, actual {tr[1]} B)")
        try:
            return h5py.File(path, "r")
        except OSError as e:
            msg = str(e)
        if "already open for write" in msg or "lock" in msg.lower():
            # a writer holds it (SWMR) or was killed: the SWMR reader opens every completed frame
            try:
                return _open_swmr(path)
            except OSError as e:
                msg = str(e)
                if ("lock" in msg.lower() or "already open" in msg) and _time.monotonic() < deadline:
                    _time.sleep(0.1)
                    continue
        if "signature" in msg:
            raise RunFileError(f"{path}: not an HDF5 file (no HDF5 signature)")
        raise RunFileError(f"{path}: corrupt ({_reason(msg)})")


def _check_run(f, path):
    """Raise :class:`RunFileError` unless ``f`` is a taichidem run file."""
    try:
        if f.attrs.get("format") is not None and "state" in f:
            raise RunFileError(f"{path}: a taichidem checkpoint, not a run file (resume from it with "
                               f"taichidem run --resume)")
        missing = [g for g in ("particles/all", "parameters", "observables", "walls") if g not in f]
        if missing:
            creator = f["h5md"].attrs.get("creator", "") if "h5md" in f else ""
            what = "an H5MD file not written by taichidem" if creator and creator != "taichidem" else \
                "not a taichidem run file"
            raise RunFileError(f"{path}: {what} (no /{missing[0]})")
    except RunFileError:
        raise
    except (OSError, KeyError, ValueError, RuntimeError) as e:
        raise RunFileError(f"{path}: corrupt ({_reason(e)})") from None


class WallTrack:
    """A wall of a run: ``name``, body-frame mesh ``vertices`` (V, 3) [m] and ``faces`` (T, 3), per-frame
    pose ``R`` (F, 3, 3) and ``t`` (F, 3) [m], ``force``/``torque`` (F, 3) [N], [N m]. Frames in which
    the wall was not in the scene (before it was put in, after it was taken out) have NaN poses and
    zero force; ``added_time`` [s] is the time a wall put in during the run went in (None for a wall
    present from the start)."""

    def __init__(self, name, vertices, faces, R, t, force, torque, material="", kind="", moving=False,
                 added_time=None):
        self.name, self.vertices, self.faces = name, vertices, faces
        self.R, self.t, self.force, self.torque = R, t, force, torque
        self.material, self.kind, self.moving = material, kind, moving
        self.added_time = added_time

    def world_vertices(self, k: int) -> np.ndarray:
        """Mesh vertices [m] in the world frame at frame ``k``."""
        if len(self.R) == 0:
            return self.vertices.copy()
        return self.vertices @ self.R[k].T + self.t[k]

    def __repr__(self):
        return f"WallTrack({self.name!r}, {len(self.vertices)} vertices, {len(self.R)} poses)"


class Run:
    """A run file opened by :func:`open_run`. Frames are read lazily.

    Attributes: ``n_frames``, ``steps`` (F,), ``times`` (F,) [s], ``counts`` (F,), ``capacity``,
    ``parameters`` (dict), ``versions``, ``config`` (dict or None), ``observables`` (name -> array,
    names such as ``kinetic_energy``, ``walls/<wall>/force``), ``walls`` (list of :class:`WallTrack`),
    ``removed`` (dict id/step/time/position), ``bounds`` ((lo, hi) or None), ``periodic``.
    """

    def __init__(self, path):
        self.path = os.fspath(path)
        self.file = None
        self.file = _open_h5(self.path)
        try:
            _check_run(self.file, self.path)
            self._load()
        except RunFileError:
            self.close()
            raise
        except (OSError, KeyError, ValueError, RuntimeError, TypeError) as e:
            self.close()
            raise RunFileError(f"{self.path}: corrupt ({_reason(e)})") from None

    def _load(self):
        f = self.file
        pa = f["particles/all"]
        self._pa = pa
        nf = int(pa["n_frames"][()]) if "n_frames" in pa else len(pa["position/step"])
        lens = [pa[f"{k}/value"].shape[0] for k in ("position", "id", "radius", "count")]
        self.n_frames = int(min([nf, len(pa["position/step"]), len(pa["position/time"])] + lens))
        F = self.n_frames
        self.steps = pa["position/step"][:F]
        self.times = pa["position/time"][:F]
        self.counts = pa["count/value"][:F]
        self.capacity = int(pa["id/value"].shape[1])
        self.fields = tuple(k for k in _VEC_FIELDS if f"{k}/value" in pa)
        pg = f["parameters"]
        self.parameters = json.loads(pg["json"][()])
        self.versions = json.loads(pg["versions"][()])
        self.config = json.loads(pg["config"][()]) if "config" in pg else None
        self.git_revision = str(pg.attrs.get("git_revision", "")) or None
        seed = int(pg.attrs.get("seed", -1))
        self.seed = None if seed < 0 else seed
        if "box/edges" in pa:
            e = pa["box/edges"][()]
            self.bounds = (e[0].copy(), e[1].copy())
            self.periodic = tuple(b == b"periodic" for b in pa["box"].attrs.get("boundary", [b"none"] * 3))
        else:
            self.bounds, self.periodic = None, (False, False, False)
        og = f["observables"]
        self.observables = {}
        for name in og:
            if name in ("step", "time"):
                continue
            if name == "walls":
                for w in og["walls"]:
                    for k in og["walls"][w]:
                        self.observables[f"walls/{w}/{k}"] = og["walls"][w][k]["value"][:F]
            else:
                self.observables[name] = og[name]["value"][:F]
        self.walls = []
        for name in f["walls"]:
            g = f["walls"][name]
            o = lambda k: self.observables.get(f"walls/{name}/{k}", np.zeros((0, 3)))  # noqa: E731
            self.walls.append(WallTrack(name, g["vertices"][()], g["faces"][()], o("orientation"), o("position"),
                                        o("force"), o("torque"), str(g.attrs.get("material", "")),
                                        str(g.attrs.get("kind", "")), bool(g.attrs.get("moving", False)),
                                        float(g.attrs["added_time"]) if "added_time" in g.attrs else None))
        rm = f["particles/removed"]
        self.removed = {k: rm[k][()] for k in ("id", "step", "time", "position")}
        self.by_id = {k: pa[f"by_id/{k}"][()] for k in ("radius", "mass", "material", "fixed")}
        self.has_contacts = "contacts" in f

    def __len__(self):
        return self.n_frames

    def _index(self, k):
        k = int(k)
        if k < 0:
            k += self.n_frames
        if not 0 <= k < self.n_frames:
            raise IndexError(f"frame {k} out of range (run has {self.n_frames} frames)")
        return k

    def frame(self, k: int, *, contacts: bool = False) -> dict:
        """Frame ``k`` (negative counts from the end) as a dict like ``Simulation.snapshot()``: ``id``,
        ``position``, ``velocity``, ``angular_velocity``, ``force`` (and ``torque`` when stored) as
        float64, ``radius``, ``material``, ``mass`` and ``fixed`` (from the per-id table), ``time``,
        ``step``; with ``contacts=True`` the contact arrays (pairs as indices into this frame)."""
        k = self._index(k)
        try:
            return self._frame(k, contacts)
        except (OSError, KeyError, RuntimeError) as e:
            raise RunFileError(f"{self.path}: frame {k} unreadable, corrupt ({_reason(e)})") from None

    def _frame(self, k, contacts):
        pa = self._pa
        n = int(self.counts[k])
        out = {"id": pa["id/value"][k, :n].astype(np.int64)}
        for name in self.fields:
            out[name] = pa[f"{name}/value"][k, :n].astype(np.float64)
        out["radius"] = pa["radius/value"][k, :n].astype(np.float64)
        out["material"] = pa["material/value"][k, :n].astype(np.int32)
        ids = out["id"]
        by = self.by_id
        ok = ids < len(by["mass"])
        out["mass"] = np.where(ok, by["mass"][np.minimum(ids, len(by["mass"]) - 1)] if len(by["mass"]) else np.nan,
                               np.nan)
        out["fixed"] = (by["fixed"][ids] == 1) if len(by["fixed"]) and ok.all() else np.zeros(n, bool)
        out["time"] = float(self.times[k])
        out["step"] = int(self.steps[k])
        if contacts:
            if not self.has_contacts:
                raise ValueError(f"{self.path}: written without contacts=True")
            c = self.file["contacts"]
            a, b = int(c["offset"][k]), int(c["offset"][k + 1])
            pid = c["pairs"][a:b]
            out["contact_pairs"] = np.searchsorted(ids, pid).astype(np.int64) if len(pid) else np.zeros((0, 2), np.int64)
            for key in ("overlap", "normal", "normal_force", "tangential_force"):
                out[f"contact_{key}"] = c[key][a:b].astype(np.float64)
            out["contact_touching"] = c["touching"][a:b].astype(bool)
            out["contact_bond"] = c["bond"][a:b].astype(bool)
        return out

    def frames(self, *, contacts: bool = False):
        """Iterate over all frames (lazily)."""
        for k in range(self.n_frames):
            yield self.frame(k, contacts=contacts)

    def trajectory(self, pid: int, field: str = "position") -> np.ndarray:
        """``field`` of particle id ``pid`` in every frame, (F, 3); NaN where the particle is absent."""
        out = np.full((self.n_frames, 3), np.nan)
        ds_id, ds = self._pa["id/value"], self._pa[f"{field}/value"]
        for k in range(self.n_frames):
            ids = ds_id[k, : int(self.counts[k])]
            j = np.searchsorted(ids, pid)
            if j < len(ids) and ids[j] == pid:
                out[k] = ds[k, j]
        return out

    def close(self):
        if self.file is not None:
            self.file.close()
            self.file = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __repr__(self):
        return f"Run({self.path!r}, {self.n_frames} frames, capacity {self.capacity})"


def open_run(path) -> Run:
    """Open a run file written by :class:`WriterHDF5` (also one still being written or killed)."""
    return Run(path)
