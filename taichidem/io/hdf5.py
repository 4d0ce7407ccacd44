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
                               on; one put in after the file was opened is not recorded)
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
"""
from __future__ import annotations

import json
import os
import subprocess
import time as _time
from importlib import metadata as _md

import h5py
import numpy as np

__all__ = ["WriterHDF5", "open_run", "Run", "WallTrack", "repair", "RunFileError", "OutputError", "versions", "git_revision", "to_json"]

_VEC_FIELDS = ("position", "velocity", "angular_velocity", "force", "torque")
_DEFAULT_FIELDS = ("position", "velocity", "angular_velocity", "force")
_LIBVER = ("v110", "v110")


def versions() -> dict:
    """Installed versions of taichidem, taichi, numpy and h5py (without importing taichi)."""
    out = {}
    for pkg in ("taichidem", "taichi", "numpy", "h5py"):
        try:
            out[pkg] = _md.version(pkg)
        except _md.PackageNotFoundError:
            out[pkg] = None
    out["hdf5"] = h5py.version.hdf5_version
    return out


def git_revision(path: str | None = None) -> str | None:
    """Git revision of the taichidem source tree (``+dirty`` if modified), or None."""
    here = path or os.path.dirname(os.path.abspath(__file__))
    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True,
                             timeout=5).stdout.strip()
        if not rev:
            return None
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=here,
                               capture_output=True, text=True, timeout=5).stdout.strip()
        return rev + ("+dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return None


def _jsonable(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, (np.bool_,)):
        return bool(o)
    if isinstance(o, (set, frozenset, tuple)):
        return list(o)
    return repr(o)


def to_json(obj) -> str:
    """JSON text of ``obj`` (numpy values converted, anything else by repr; inf/nan kept as JSON5 words)."""
    return json.dumps(obj, default=_jsonable, sort_keys=False)


class OutputError(OSError):
    """Writing an output file (run file, checkpoint) failed, e.g. the disk is full (``errno`` ENOSPC).
    ``str(e)`` is one line naming the file, the cause and what is still good."""

    def __init__(self, errno, message, filename=None):
        super().__init__(errno, message)
        self.message, self.path = message, filename

    def __str__(self):
        return self.message


#: h5py files libhdf5 failed to close: kept referenced, since deallocating them crashes the process
_BROKEN = []


def _is_enospc(e) -> bool:
    import errno as _errno
    while e is not None:
        if getattr(e, "errno", None) == _errno.ENOSPC or "No space left on device" in str(e) \
                or "errno = 28," in str(e):
            return True
        e = e.__cause__ or e.__context__
    return False


def _identity_pose():
    return {"R": np.eye(3), "t": np.zeros(3)}


class WriterHDF5:
    """Operation writing frames of a simulation to an HDF5 file (layout: see the module docstring).

    Parameters
    ----------
    path: output file (``.h5``); an XDMF sidecar ``<path>.xdmf`` and its companion ``<path>.xdmf.h5``
        (per-frame virtual datasets, see :mod:`taichidem.io.xdmf`) are written on :meth:`close`.
    trigger: when to write (default ``Every(steps=1000)``); used by ``Simulation.add_operation``.
    precision: ``"f32"`` (default) or ``"f64"`` for the per-particle float data.
    contacts: also store the contact network of every frame.
    compression: gzip level 1 + shuffle (True) or none.
    observables: extra ``{name: f(sim) -> float or array}`` recorded every frame under /observables.
    fields: per-particle vector fields to store (subset of position, velocity, angular_velocity,
        force, torque; position is always stored).
    initial: write a frame when attached (the state before the first step).
    seed, config: stored under /parameters (the seed and the resolved study config, JSON-able).
    xdmf: write the XDMF sidecar on close.
    mode: ``"w"`` (new file) or ``"a"`` (append to an existing run, e.g. after a restart: frames
        after the simulation's current step are dropped first).
    """

    def __init__(self, path, *, trigger=None, precision: str = "f32", contacts: bool = False,
                 compression: bool = True, observables: dict | None = None, fields=_DEFAULT_FIELDS,
                 initial: bool = True, seed=None, config=None, xdmf: bool = True, mode: str = "w"):
        if trigger is None:
            from ..triggers import Every
            trigger = Every(steps=1000)
        if precision not in ("f32", "f64"):
            raise ValueError(f"WriterHDF5: precision={precision!r} must be 'f32' or 'f64'")
        if mode not in ("w", "a"):
            raise ValueError(f"WriterHDF5: mode={mode!r} must be 'w' or 'a'")
        fields = tuple(fields)
        bad = [f for f in fields if f not in _VEC_FIELDS]
        if bad:
            raise ValueError(f"WriterHDF5: unknown fields {bad}; choose from {_VEC_FIELDS}")
        if "position" not in fields:
            fields = ("position",) + fields
        obs = dict(observables or {})
        for k, fn in obs.items():
            if not callable(fn):
                raise TypeError(f"WriterHDF5: observable {k!r} is not callable")
            if "/" in k or k in ("kinetic_energy", "n_particles", "n_removed", "walls"):
                raise ValueError(f"WriterHDF5: observable name {k!r} is reserved or contains '/'")
        self.path = os.fspath(path)
        self.trigger = trigger
        self.precision = precision
        self.dtype = np.float32 if precision == "f32" else np.float64
        self.contacts = bool(contacts)
        self.compression = bool(compression)
        self.observables = obs
        self.fields = fields
        self.initial = bool(initial)
        self.seed = seed
        self.config = config
        self.xdmf = bool(xdmf)
        self.mode = mode
        self.file = None
        self.failed = None
        self.n_frames = 0
        self.bytes_written = 0
        self.write_time = 0.0

    # ------------------------------------------------------------------ set-up
    def _comp(self):
        return dict(compression="gzip", compression_opts=1, shuffle=True) if self.compression else {}

    #: bytes kept free next to the run file (a hidden ``.<name>.reserve`` file) and released when the
    #: disk fills up, so that HDF5 can still flush its metadata and close the file cleanly: the frames
    #: written so far stay readable by any tool (libhdf5 crashes the process when it cannot close a file)
    RESERVE = 1 << 20

    def _reserve_path(self):
        d, b = os.path.split(os.path.abspath(self.path))
        return os.path.join(d, f".{b}.reserve")

    def _make_reserve(self):
        p = self._reserve_path()
        try:
            with open(p, "wb") as fh:
                fh.write(b"\0" * self.RESERVE)
                fh.flush()
                os.fsync(fh.fileno())
        except OSError:
            _remove(p)
            raise

    def _release_reserve(self):
        _remove(self._reserve_path())

    def attach(self, sim) -> None:
        if self.file is not None:
            raise RuntimeError("WriterHDF5: already attached")
        if self.failed is not None:
            raise self.failed
        try:
            d = os.path.dirname(os.path.abspath(self.path))
            os.makedirs(d, exist_ok=True)
            self._make_reserve()
            if self.mode == "a" and os.path.exists(self.path):
                self._open_append(sim)
            else:
                self._create(sim)
        except (OSError, RuntimeError) as e:
            if isinstance(e, RunFileError):
                raise
            self._fail(e, "creating the file" if self.mode == "w" else "opening the file")
        if self.initial and (self.mode == "w" or self.n_frames == 0):
            self(sim)

    def _fail(self, e, what):
        """The file could not be written: release the reserve, close the file (what is flushed stays
        readable), and raise :class:`OutputError` (one line) -- again on every later call."""
        nospace = _is_enospc(e)
        self._release_reserve()
        f, self.file = self.file, None
        if f is not None:
            try:
                f.close()
            except Exception:  # noqa: BLE001 -- HDF5 could not close it: never let h5py deallocate it
                _BROKEN.append(f)
        import errno as _errno
        code = _errno.ENOSPC if nospace else (getattr(e, "errno", None) or _errno.EIO)
        why = "No space left on device" if nospace else _reason(e)
        done = f"frames 0..{self.n_frames - 1} are complete" if self.n_frames else "no complete frame"
        self.failed = OutputError(code, f"{self.path}: {why} ({what}; {done})", self.path)
        raise self.failed from None

    def _create(self, sim):
        snap = sim.snapshot(contacts=False)
        n = len(snap["id"])
        C = max(int(getattr(sim, "capacity", n) or n), n, 1)
        self.capacity = C
        d = os.path.dirname(os.path.abspath(self.path))
        os.makedirs(d, exist_ok=True)
        f = h5py.File(self.path, "w", libver=_LIBVER)
        self.file = f
        f.create_group("h5md").attrs.update({"version": np.array([1, 1]), "creator": "taichidem",
                                             "creator_version": versions().get("taichidem") or ""})
        pa = f.create_group("particles/all")
        scene = getattr(sim, "scene", None)
        box = pa.create_group("box")
        box.attrs["dimension"] = 3
        if scene is not None:
            box.create_dataset("edges", data=np.stack([scene.lo, scene.hi]).astype(np.float64))
            box.attrs["boundary"] = np.array(["periodic" if p else "none" for p in scene.periodic], dtype="S8")
        comp = self._comp()
        dt = self.dtype
        step = pa.create_dataset("position/step", shape=(0,), maxshape=(None,), dtype=np.int64, chunks=(1024,))
        tim = pa.create_dataset("position/time", shape=(0,), maxshape=(None,), dtype=np.float64, chunks=(1024,))
        self._ds = {}
        for name in self.fields:
            self._ds[name] = pa.create_dataset(f"{name}/value", shape=(0, C, 3), maxshape=(None, None, 3),
                                               chunks=(1, C, 3), dtype=dt, fillvalue=np.nan, **comp)
        self._ds["radius"] = pa.create_dataset("radius/value", shape=(0, C), maxshape=(None, None), chunks=(1, C),
                                               dtype=dt, fillvalue=np.nan, **comp)
        self._ds["id"] = pa.create_dataset("id/value", shape=(0, C), maxshape=(None, None), chunks=(1, C),
                                           dtype=np.int64, fillvalue=-1, **comp)
        self._ds["material"] = pa.create_dataset("material/value", shape=(0, C), maxshape=(None, None),
                                                 chunks=(1, C), dtype=np.int32, fillvalue=-1, **comp)
        self._ds["count"] = pa.create_dataset("count/value", shape=(0,), maxshape=(None,), dtype=np.int32,
                                              chunks=(1024,))
        for name in list(self._ds):
            if name != "position":
                pa[f"{name}/step"] = step
                pa[f"{name}/time"] = tim
        self._step, self._time = step, tim
        bid = pa.create_group("by_id")
        self._by = {k: bid.create_dataset(k, shape=(0,), maxshape=(None,), dtype=t, chunks=(4096,), fillvalue=fv)
                    for k, t, fv in (("radius", np.float64, np.nan), ("mass", np.float64, np.nan),
                                     ("material", np.int32, -1), ("fixed", np.int8, -1))}
        self._known = np.zeros(0, bool)
        rm = f.create_group("particles/removed")
        self._rm = {"id": rm.create_dataset("id", shape=(0,), maxshape=(None,), dtype=np.int64, chunks=(4096,)),
                    "step": rm.create_dataset("step", shape=(0,), maxshape=(None,), dtype=np.int64, chunks=(4096,)),
                    "time": rm.create_dataset("time", shape=(0,), maxshape=(None,), dtype=np.float64, chunks=(4096,)),
                    "position": rm.create_dataset("position", shape=(0, 3), maxshape=(None, 3), dtype=np.float64,
                                                  chunks=(4096, 3))}
        self._n_removed_entries = 0
        self._nf = pa.create_dataset("n_frames", data=np.int64(0))
        # contacts
        if self.contacts:
            cg = f.create_group("contacts")
            self._c = {"offset": cg.create_dataset("offset", data=np.zeros(1, np.int64), maxshape=(None,),
                                                   chunks=(1024,))}
            for k, shp, t in (("pairs", (2,), np.int64), ("overlap", (), dt), ("normal", (3,), dt),
                              ("normal_force", (), dt), ("tangential_force", (3,), dt), ("touching", (), np.bool_),
                              ("bond", (), np.bool_)):
                self._c[k] = cg.create_dataset(k, shape=(0,) + shp, maxshape=(None,) + shp, dtype=t,
                                               chunks=(16384,) + shp, **comp)
        # observables
        og = f.create_group("observables")
        self._obs = {}
        self._obs_step = og.create_dataset("step", shape=(0,), maxshape=(None,), dtype=np.int64, chunks=(1024,))
        self._obs_time = og.create_dataset("time", shape=(0,), maxshape=(None,), dtype=np.float64, chunks=(1024,))
        sample = {"kinetic_energy": 0.0, "n_particles": 0, "n_removed": 0}
        for k, fn in self.observables.items():
            sample[k] = np.asarray(fn(sim))
        for k, v in sample.items():
            v = np.asarray(v)
            t = np.int64 if np.issubdtype(v.dtype, np.integer) else np.float64
            self._obs[k] = og.create_dataset(f"{k}/value", shape=(0,) + v.shape, maxshape=(None,) + v.shape,
                                             dtype=t, chunks=(max(1, 1024 // max(1, v.size)),) + v.shape)
            og[f"{k}/step"] = self._obs_step
            og[f"{k}/time"] = self._obs_time
        # walls
        self._walls = []
        wg = f.create_group("walls")
        walls = list(getattr(scene, "walls", []) or [])
        extent = (np.asarray(scene.lo), np.asarray(scene.hi)) if scene is not None else None
        for w in walls:
            g = wg.create_group(w.name)
            g.attrs["material"] = getattr(w.material, "name", str(w.material))
            g.attrs["kind"] = type(w.wall).__name__
            moving = w.motion is not None
            g.attrs["moving"] = moving
            try:
                m = w.wall.trimesh(extent=extent)
                V, T = np.asarray(m.vertices, np.float64), np.asarray(m.faces, np.int64)
            except Exception:  # a wall without a mesh: store none
                V, T = np.zeros((0, 3)), np.zeros((0, 3), np.int64)
            g.create_dataset("vertices", data=V)
            g.create_dataset("faces", data=T)
            wv = None
            if moving and len(V):
                wv = g.create_dataset("world_vertices/value", shape=(0, len(V), 3), maxshape=(None, len(V), 3),
                                      dtype=dt, chunks=(1, len(V), 3), **comp)
                g["world_vertices/step"] = self._obs_step
                g["world_vertices/time"] = self._obs_time
            ob = {}
            for k, shp in (("force", (3,)), ("torque", (3,)), ("position", (3,)), ("orientation", (3, 3))):
                ob[k] = og.create_dataset(f"walls/{w.name}/{k}/value", shape=(0,) + shp, maxshape=(None,) + shp,
                                          dtype=np.float64, chunks=(256,) + shp)
                og[f"walls/{w.name}/{k}/step"] = self._obs_step
                og[f"walls/{w.name}/{k}/time"] = self._obs_time
            self._walls.append((w.name, V, wv, ob))
        # parameters
        pg = f.create_group("parameters")
        params = sim.parameters() if hasattr(sim, "parameters") else {}
        pg.create_dataset("json", data=to_json(params))
        pg.create_dataset("versions", data=to_json(versions()))
        if self.config is not None:
            pg.create_dataset("config", data=to_json(self.config))
        rev = git_revision()
        pg.attrs["git_revision"] = rev or ""
        pg.attrs["seed"] = -1 if self.seed is None else int(self.seed)
        pg.attrs["created"] = _time.strftime("%Y-%m-%dT%H:%M:%S")
        pa.attrs["capacity"] = C
        pa.attrs["precision"] = self.precision
        f.flush()
        f.swmr_mode = True
        self.n_frames = 0

    def _open_append(self, sim):
        path = self.path
        try:
            f = h5py.File(path, "r+", libver=_LIBVER)
        except OSError:
            repair(path)
            f = h5py.File(path, "r+", libver=_LIBVER)
        self.file = f
        pa = f["particles/all"]
        nf = int(pa["n_frames"][()])
        steps = pa["position/step"][:nf]
        keep = int(np.searchsorted(steps, sim.step, side="right"))
        self.capacity = int(pa["id/value"].shape[1])
        self.precision = str(pa.attrs.get("precision", self.precision))
        self.dtype = np.float32 if self.precision == "f32" else np.float64
        self._step, self._time = pa["position/step"], pa["position/time"]
        self._ds = {k: pa[f"{k}/value"] for k in _VEC_FIELDS if f"{k}/value" in pa}
        self.fields = tuple(k for k in _VEC_FIELDS if k in self._ds)
        for k in ("radius", "id", "material", "count"):
            self._ds[k] = pa[f"{k}/value"]
        self._by = {k: pa[f"by_id/{k}"] for k in ("radius", "mass", "material", "fixed")}
        self._known = pa["by_id/material"][:] >= 0
        rm = f["particles/removed"]
        self._rm = {k: rm[k] for k in ("id", "step", "time", "position")}
        og = f["observables"]
        self._obs_step, self._obs_time = og["step"], og["time"]
        self._obs = {k: og[f"{k}/value"] for k in og if k not in ("step", "time", "walls")}
        self._walls = []
        for name in f["walls"]:
            g = f["walls"][name]
            wv = g["world_vertices/value"] if "world_vertices" in g else None
            ob = {k: og[f"walls/{name}/{k}/value"] for k in ("force", "torque", "position", "orientation")}
            self._walls.append((name, g["vertices"][:], wv, ob))
        self.contacts = "contacts" in f
        if self.contacts:
            self._c = {k: f["contacts"][k] for k in f["contacts"]}
        # drop frames after the restart step
        for ds in [self._step, self._time, *self._ds.values(), self._obs_step, self._obs_time, *self._obs.values(),
                   *[d for _, _, wv, ob in self._walls for d in ([wv] if wv is not None else []) + list(ob.values())]]:
            if ds.shape[0] > keep:
                ds.resize(keep, axis=0)
        if self.contacts:
            off = self._c["offset"][: keep + 1]
            self._c["offset"].resize(keep + 1, axis=0)
            for k, ds in self._c.items():
                if k != "offset":
                    ds.resize(int(off[-1]), axis=0)
        n_rm = int(np.sum(self._rm["step"][:] <= sim.step))
        for ds in self._rm.values():
            ds.resize(n_rm, axis=0)
        self._n_removed_entries = len(getattr(sim, "removed", []) or [])
        self._nf = pa["n_frames"]
        self._nf[()] = keep
        self.n_frames = keep
        f.flush()
        f.swmr_mode = True

    # ------------------------------------------------------------------ writing
    def __call__(self, sim) -> None:
        if self.failed is not None:
            raise self.failed
        if self.file is None:
            self.attach(sim)
            if self.initial:
                return
        try:
            self._write(sim)
        except (OSError, RuntimeError) as e:
            if self.file is None:
                raise
            self._fail(e, f"writing frame {self.n_frames}")

    def _write(self, sim) -> None:
        t0 = _time.perf_counter()
        snap = sim.snapshot(contacts=self.contacts)
        k = self.n_frames
        ids = np.asarray(snap["id"], np.int64)
        n = len(ids)
        if n > self.capacity:
            C = n
            for name, ds in self._ds.items():
                if name != "count":
                    ds.resize(C, axis=1)
            self.capacity = C
        C = self.capacity
        nb = 0

        def put(ds, arr, fill):
            nonlocal nb
            full = np.full((C,) + arr.shape[1:], fill, dtype=ds.dtype)
            full[:n] = arr
            ds.resize(k + 1, axis=0)
            ds[k] = full
            nb += full.nbytes

        for name in self.fields:
            put(self._ds[name], np.asarray(snap[name]), np.nan)
        put(self._ds["radius"], np.asarray(snap["radius"]), np.nan)
        put(self._ds["id"], ids, -1)
        put(self._ds["material"], np.asarray(snap["material"]), -1)
        cnt = self._ds["count"]
        cnt.resize(k + 1, axis=0)
        cnt[k] = n
        # static per-id data
        if n:
            mx = int(ids.max()) + 1
            if mx > len(self._known):
                self._known = np.concatenate([self._known, np.zeros(mx - len(self._known), bool)])
                for ds in self._by.values():
                    ds.resize(mx, axis=0)
            new = ~self._known[ids]
            if new.any():
                sel = ids[new]
                lo, hi = int(sel.min()), int(sel.max()) + 1
                for key, src in (("radius", snap["radius"]), ("mass", snap.get("mass", np.full(n, np.nan))),
                                 ("material", snap["material"]), ("fixed", np.asarray(snap.get("fixed", np.zeros(n)),
                                                                                      np.int8))):
                    ds = self._by[key]
                    cur = ds[lo:hi]
                    m = new & (ids >= lo) & (ids < hi)
                    cur[ids[m] - lo] = np.asarray(src)[m]
                    ds[lo:hi] = cur
                self._known[sel] = True
        # removed particles
        removed = getattr(sim, "removed", None) or []
        if len(removed) > self._n_removed_entries:
            rows = removed[self._n_removed_entries:]
            rid = np.concatenate([np.asarray(r["ids"], np.int64) for r in rows])
            rst = np.concatenate([np.full(len(r["ids"]), r["step"], np.int64) for r in rows])
            rtm = np.concatenate([np.full(len(r["ids"]), r["time"], np.float64) for r in rows])
            rpx = np.concatenate([np.asarray(r["positions"], np.float64).reshape(-1, 3) for r in rows])
            m0 = self._rm["id"].shape[0]
            for key, arr in (("id", rid), ("step", rst), ("time", rtm), ("position", rpx)):
                self._rm[key].resize(m0 + len(rid), axis=0)
                self._rm[key][m0:] = arr
            self._n_removed_entries = len(removed)
        # contacts (pairs stored as particle ids)
        if self.contacts:
            c = self._c
            pairs = np.asarray(snap["contact_pairs"], np.int64).reshape(-1, 2)
            M = len(pairs)
            m0 = int(c["offset"][k])
            vals = {"pairs": ids[pairs] if M else pairs, "overlap": snap["contact_overlap"],
                    "normal": snap["contact_normal"], "normal_force": snap["contact_normal_force"],
                    "tangential_force": snap["contact_tangential_force"], "touching": snap["contact_touching"],
                    "bond": snap["contact_bond"]}
            for key, arr in vals.items():
                c[key].resize(m0 + M, axis=0)
                if M:
                    c[key][m0:] = np.asarray(arr).reshape((M,) + c[key].shape[1:])
            c["offset"].resize(k + 2, axis=0)
            c["offset"][k + 1] = m0 + M
        # observables
        ke = float(sim.kinetic_energy()) if hasattr(sim, "kinetic_energy") else float(
            0.5 * np.sum(np.asarray(snap.get("mass", 0.0)) * np.sum(np.asarray(snap["velocity"]) ** 2, axis=1)))
        vals = {"kinetic_energy": ke, "n_particles": n, "n_removed": int(getattr(sim, "n_removed", 0))}
        for key, fn in self.observables.items():
            vals[key] = fn(sim)
        for key, v in vals.items():
            ds = self._obs[key]
            ds.resize(k + 1, axis=0)
            ds[k] = np.asarray(v, dtype=ds.dtype).reshape(ds.shape[1:])
        react = sim.wall_reactions() if hasattr(sim, "wall_reactions") else {}
        present = ({w.name for w in sim.scene.walls} if hasattr(getattr(sim, "scene", None), "walls") else None)
        for name, V, wv, ob in self._walls:
            if present is not None and name not in present:
                # taken out during the run (Simulation.remove_wall): a NaN pose marks the frames without it
                pose = {"R": np.full((3, 3), np.nan), "t": np.full(3, np.nan)}
            else:
                pose = sim.wall_pose(name) if hasattr(sim, "wall_pose") else _identity_pose()
            R, t = np.asarray(pose["R"], float), np.asarray(pose["t"], float)
            F, T = react.get(name, (np.zeros(3), np.zeros(3)))
            for key, v in (("force", F), ("torque", T), ("position", t), ("orientation", R)):
                ob[key].resize(k + 1, axis=0)
                ob[key][k] = v
            if wv is not None:
                wv.resize(k + 1, axis=0)
                wv[k] = (V @ R.T + t).astype(wv.dtype)
        for ds in (self._obs_step, self._step):
            ds.resize(k + 1, axis=0)
            ds[k] = int(snap["step"])
        for ds in (self._obs_time, self._time):
            ds.resize(k + 1, axis=0)
            ds[k] = float(snap["time"])
        self.file.flush()
        self._nf[()] = k + 1        # the frame counter goes last
        self.file.flush()
        self.n_frames = k + 1
        self.bytes_written += nb
        self.write_time += _time.perf_counter() - t0

    # ------------------------------------------------------------------ closing
    def finalize(self, sim=None) -> None:
        """Write a last frame if the simulation moved on since the last one, then close."""
        if self.file is not None and sim is not None and self.n_frames and int(self._step[self.n_frames - 1]) != sim.step:
            self(sim)
        self.close()

    def flush(self) -> None:
        if self.file is not None:
            self.file.flush()

    def close(self) -> None:
        """Close the file and write the XDMF sidecar (idempotent)."""
        if self.file is None:
            return
        try:
            self.file.flush()
            self.file.close()
        except (OSError, RuntimeError) as e:
            self._fail(e, "closing the file")
        self.file = None
        self._release_reserve()
        if self.xdmf:
            from .xdmf import write_xdmf
            try:
                write_xdmf(self.path)
            except OSError as e:
                _remove(self.path + ".xdmf")
                _remove(self.path + ".xdmf.h5")
                raise OutputError(getattr(e, "errno", None) or 5,
                                  f"{self.path}.xdmf: {e.strerror or _reason(e)} (the run file is complete)",
                                  self.path + ".xdmf") from None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def state_dict(self) -> dict:
        return {"n_frames": self.n_frames}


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
    pose ``R`` (F, 3, 3) and ``t`` (F, 3) [m], ``force``/``torque`` (F, 3) [N], [N m]."""

    def __init__(self, name, vertices, faces, R, t, force, torque, material="", kind="", moving=False):
        self.name, self.vertices, self.faces = name, vertices, faces
        self.R, self.t, self.force, self.torque = R, t, force, torque
        self.material, self.kind, self.moving = material, kind, moving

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
                                        str(g.attrs.get("kind", "")), bool(g.attrs.get("moving", False))))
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
    from .xdmf import write_xdmf
    write_xdmf(target)
    if report is not None:
        report.update(frames=nf, frames_in_file=counter, salvaged=padded is not None)
    return target


def _remove(p):
    try:
        os.remove(p)
    except FileNotFoundError:
        pass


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
