"""The run-file writer :class:`WriterHDF5`: an operation that writes frames, contacts, walls and observables of a
simulation in SWMR mode (layout: :mod:`taichidem.io.hdf5`), flushed after every frame.
"""
from __future__ import annotations

import os
import time as _time

import h5py
import numpy as np

from .base import (OutputError, _BROKEN, _DEFAULT_FIELDS, _LIBVER, _VEC_FIELDS, _identity_pose, _is_enospc,
                   _remove, git_revision, to_json, versions)
from .reader import RunFileError, _reason
from .recovery import repair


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
            from ...triggers import Every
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
        f.create_group("walls")
        for w in list(getattr(scene, "walls", []) or []):
            self._walls.append(self._create_wall(f, w, scene))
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

    @staticmethod
    def _wall_mesh(wall, scene):
        """Body-frame mesh of a wall for the file: vertices (V, 3) [m] and faces (T, 3); none for a wall
        without a mesh."""
        extent = (np.asarray(scene.lo), np.asarray(scene.hi)) if scene is not None else None
        try:
            m = wall.trimesh(extent=extent)
            return np.asarray(m.vertices, np.float64), np.asarray(m.faces, np.int64)
        except Exception:  # a wall without a mesh: store none
            return np.zeros((0, 3)), np.zeros((0, 3), np.int64)

    def _create_wall(self, f, w, scene, added=None):
        """The groups and datasets of wall entry ``w``. ``added``: ``(step, time [s])`` of a wall put in
        during the run, whose ``n_frames`` earlier frames get NaN poses (and world vertices) and zero
        reactions; it is recorded as moving (a pose per frame), so readers show it from then on."""
        og = f["observables"]
        g = f["walls"].create_group(w.name)
        g.attrs["material"] = getattr(w.material, "name", str(w.material))
        g.attrs["kind"] = type(w.wall).__name__
        moving = w.motion is not None or added is not None
        g.attrs["moving"] = moving
        k0 = 0
        if added is not None:
            g.attrs["added_step"], g.attrs["added_time"] = int(added[0]), float(added[1])
            k0 = self.n_frames
        V, T = self._wall_mesh(w.wall, scene)
        g.create_dataset("vertices", data=V)
        g.create_dataset("faces", data=T)
        late = {"fillvalue": np.nan} if k0 else {}
        wv = None
        if moving and len(V):
            wv = g.create_dataset("world_vertices/value", shape=(k0, len(V), 3), maxshape=(None, len(V), 3),
                                  dtype=self.dtype, chunks=(1, len(V), 3), **late, **self._comp())
            g["world_vertices/step"] = self._obs_step
            g["world_vertices/time"] = self._obs_time
        ob = {}
        for k, shp in (("force", (3,)), ("torque", (3,)), ("position", (3,)), ("orientation", (3, 3))):
            fill = late if k in ("position", "orientation") else {}
            ob[k] = og.create_dataset(f"walls/{w.name}/{k}/value", shape=(k0,) + shp, maxshape=(None,) + shp,
                                      dtype=np.float64, chunks=(256,) + shp, **fill)
            og[f"walls/{w.name}/{k}/step"] = self._obs_step
            og[f"walls/{w.name}/{k}/time"] = self._obs_time
        return (w.name, V, wv, ob)

    def check_new_wall(self, sim, entry) -> None:
        """Called by ``Simulation.add_wall`` before the wall goes in: a wall whose name the file holds
        already (one taken out earlier) must have the same geometry, or it is refused here."""
        if self.file is None:
            return
        for name, V, _, _ in self._walls:
            if name == entry.name:
                V_new, _ = self._wall_mesh(entry.wall, getattr(sim, "scene", None))
                if V_new.shape != V.shape or not np.array_equal(V_new, V):
                    from ... import checks
                    checks.fail(f"WriterHDF5 {self.path!r}", "wall name", entry.name, None,
                                f"is recorded in the run file with another geometry ({len(V)} mesh vertices, now "
                                f"{len(V_new)}); put the new wall in under another name")

    def _add_walls(self, sim, entries) -> None:
        """Record walls put in during the run (``Simulation.add_wall``). An SWMR writer cannot create
        datasets, so the file is closed, opened again out of SWMR mode, given the walls' groups (as
        :meth:`_create_wall`), and switched back to SWMR; a reader that follows the file live sees
        them once it opens the file again."""
        changes = {c["wall"]: (c["step"], c["time"]) for c in getattr(sim, "wall_changes", []) if c["change"] == "added"}
        self.file.flush()
        self.file.close()
        self.file = None
        f = h5py.File(self.path, "r+", libver=_LIBVER)
        self.file = f
        self._bind(f)
        for w in entries:
            self._walls.append(self._create_wall(f, w, sim.scene, added=changes.get(w.name, (sim.step, sim.time))))
        f.flush()
        f.swmr_mode = True

    def _bind(self, f) -> None:
        """The dataset handles of an open run file (after opening it again)."""
        pa = f["particles/all"]
        self._step, self._time = pa["position/step"], pa["position/time"]
        self._ds = {k: pa[f"{k}/value"] for k in _VEC_FIELDS if f"{k}/value" in pa}
        self.fields = tuple(k for k in _VEC_FIELDS if k in self._ds)
        for k in ("radius", "id", "material", "count"):
            self._ds[k] = pa[f"{k}/value"]
        self._by = {k: pa[f"by_id/{k}"] for k in ("radius", "mass", "material", "fixed")}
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
        self._nf = pa["n_frames"]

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
        self._bind(f)
        self._known = pa["by_id/material"][:] >= 0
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
        walls = list(getattr(getattr(sim, "scene", None), "walls", None) or [])
        known = {w[0] for w in self._walls}
        new_walls = [w for w in walls if w.name not in known]
        if new_walls:                      # put in during the run (Simulation.add_wall)
            self._add_walls(sim, new_walls)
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
            from ..xdmf import write_xdmf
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
