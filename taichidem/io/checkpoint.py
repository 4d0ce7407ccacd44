"""Checkpoints: ``Simulation.state_dict()`` to and from HDF5 (``.h5``) or numpy (``.npz``) files.

A checkpoint restores a run bit-for-bit into a fresh :class:`~taichidem.Simulation` built from the same
scene and model on the same backend (CPU with ``fast_math=False`` is deterministic). Arrays keep their
dtype exactly; nested dicts become HDF5 groups; lists (``removed``, ``operations``) become groups with
an attribute ``__list__`` = length and members ``"0"``, ``"1"``, ...; ``None`` becomes an empty group
with ``__none__``; Python scalars become attributes (``__value__``) of a group, typed by ``__type__``.
In ``.npz`` files the same tree is flattened to ``a/b/0/c`` keys, with the structure stored as JSON
under ``__tree__``. Files are written to a temporary name and renamed, so a kill never leaves a half
written checkpoint under the final name.

Restore a run with :meth:`Simulation.restore(path) <taichidem.Simulation.restore>`; ``load_checkpoint``
and ``restore`` here are deprecated aliases of it (they warn).
"""
from __future__ import annotations

import glob
import json
import os
import warnings

import h5py
import numpy as np

__all__ = ["save_checkpoint", "load_checkpoint", "read_checkpoint", "restore", "Checkpointer"]

_FORMAT = "taichidem-checkpoint-1"


# ---------------------------------------------------------------------------------------------- h5 tree
def _h5_write(g, obj):
    if obj is None:
        g.attrs["__none__"] = True
    elif isinstance(obj, dict):
        g.attrs["__dict__"] = True
        for k, v in obj.items():
            _h5_put(g, str(k), v)
    elif isinstance(obj, (list, tuple)):
        g.attrs["__list__"] = len(obj)
        for i, v in enumerate(obj):
            _h5_put(g, str(i), v)
    else:
        raise TypeError(f"checkpoint: cannot store {type(obj).__name__}")


def _h5_put(g, key, v):
    if isinstance(v, np.ndarray) or isinstance(v, np.generic):
        g.create_dataset(key, data=np.asarray(v))
    elif isinstance(v, (bool, int, float, str)):
        s = g.create_group(key)
        s.attrs["__type__"] = type(v).__name__
        s.attrs["__value__"] = v if not isinstance(v, bool) else int(v)
    else:
        _h5_write(g.create_group(key), v)


def _h5_read(obj):
    if isinstance(obj, h5py.Dataset):
        return obj[()] if obj.shape != () else obj[()]
    a = obj.attrs
    if "__type__" in a:
        t = a["__type__"]
        t = t.decode() if isinstance(t, bytes) else str(t)
        v = a["__value__"]
        return {"bool": lambda x: bool(x), "int": int, "float": float,
                "str": lambda x: x.decode() if isinstance(x, bytes) else str(x)}[t](v)
    if a.get("__none__", False):
        return None
    if "__list__" in a:
        return [_h5_read(obj[str(i)]) for i in range(int(a["__list__"]))]
    return {k: _h5_read(obj[k]) for k in obj}


# ---------------------------------------------------------------------------------------------- npz tree
def _flatten(obj, prefix, arrays):
    if obj is None:
        return None
    if isinstance(obj, dict):
        return {"d": {str(k): _flatten(v, f"{prefix}{k}/", arrays) for k, v in obj.items()}}
    if isinstance(obj, (list, tuple)):
        return {"l": [_flatten(v, f"{prefix}{i}/", arrays) for i, v in enumerate(obj)]}
    if isinstance(obj, (np.ndarray, np.generic)):
        key = prefix.rstrip("/")
        arrays[key] = np.asarray(obj)
        return {"a": key}
    if isinstance(obj, (bool, int, float, str)):
        return {"s": obj, "t": type(obj).__name__}
    raise TypeError(f"checkpoint: cannot store {type(obj).__name__}")


def _unflatten(tree, arrays):
    if tree is None:
        return None
    if "d" in tree:
        return {k: _unflatten(v, arrays) for k, v in tree["d"].items()}
    if "l" in tree:
        return [_unflatten(v, arrays) for v in tree["l"]]
    if "a" in tree:
        return arrays[tree["a"]]
    return {"bool": bool, "int": int, "float": float, "str": str}[tree["t"]](tree["s"])


# ---------------------------------------------------------------------------------------------- API
def _meta(sim) -> dict:
    from .hdf5.base import versions
    return {"format": _FORMAT, "step": int(sim.step), "time": float(sim.time), "dt": float(sim.dt),
            "capacity": int(getattr(sim, "capacity", 0)), "versions": versions()}


def save_checkpoint(sim, path) -> str:
    """Write ``sim.state_dict()`` to ``path`` (``.npz`` -> numpy archive, anything else -> HDF5).
    Returns the path.

    The file is built in memory, written to ``path + '.tmp'``, synced and renamed over ``path``: a kill or
    a full disk leaves any earlier file under ``path`` (and every other checkpoint) intact. A failed write
    removes the temporary file and raises :class:`~taichidem.io.hdf5.OutputError` (one line; ``errno``
    ENOSPC when the disk is full)."""
    import io
    from .hdf5.base import OutputError, _is_enospc
    path = os.fspath(path)
    st = sim.state_dict()
    meta = _meta(sim)
    d = os.path.dirname(os.path.abspath(path))
    os.makedirs(d, exist_ok=True)
    tmp = path + ".tmp"
    buf = io.BytesIO()
    if path.endswith(".npz"):
        arrays = {}
        tree = _flatten(st, "", arrays)
        arrays["__tree__"] = np.array(json.dumps(tree))
        arrays["__meta__"] = np.array(json.dumps(meta))
        np.savez(buf, **arrays)
    else:
        # in memory first: libhdf5 cannot close (and then crashes) a file whose writes failed
        with h5py.File(buf, "w") as f:
            f.attrs["format"] = _FORMAT
            f.attrs["meta"] = json.dumps(meta)
            _h5_write(f.create_group("state"), st)
    try:
        with open(tmp, "wb") as fh:
            fh.write(buf.getbuffer())
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException as e:
        try:
            os.remove(tmp)
        except OSError:
            pass
        if not isinstance(e, OSError):
            raise
        why = "No space left on device" if _is_enospc(e) else (e.strerror or str(e))
        raise OutputError(e.errno, f"{path}: {why} (checkpoint not written; earlier checkpoints are intact)",
                          path) from None
    return path


def read_checkpoint(path) -> tuple[dict, dict]:
    """``(state_dict, meta)`` of a checkpoint file (meta: step, time, dt, capacity, versions)."""
    path = os.fspath(path)
    if path.endswith(".npz"):
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        tree = json.loads(str(arrays.pop("__tree__")))
        meta = json.loads(str(arrays.pop("__meta__")))
        return _unflatten(tree, arrays), meta
    with h5py.File(path, "r") as f:
        if f.attrs.get("format") != _FORMAT:
            raise ValueError(f"{path}: not a taichidem checkpoint")
        return _h5_read(f["state"]), json.loads(f.attrs["meta"])


def load_checkpoint(sim, path) -> dict:
    """Deprecated: use :meth:`Simulation.restore(path) <taichidem.Simulation.restore>` (warns).

    Loads the checkpoint at ``path`` into ``sim`` and returns its meta dict (step, time, dt, capacity,
    versions), which :func:`read_checkpoint` also gives."""
    warnings.warn("taichidem.io.load_checkpoint(sim, path) is deprecated; use sim.restore(path) "
                  "(Simulation.restore; read_checkpoint(path) gives the meta dict)",
                  DeprecationWarning, stacklevel=2)
    st, meta = read_checkpoint(path)
    sim.load_state_dict(st)
    return meta


def restore(sim, path):
    """Deprecated: use :meth:`Simulation.restore(path) <taichidem.Simulation.restore>` (warns); returns
    ``sim``."""
    warnings.warn("taichidem.io.restore(sim, path) is deprecated; use sim.restore(path) (Simulation.restore)",
                  DeprecationWarning, stacklevel=2)
    return sim.restore(path)


class Checkpointer:
    """Operation writing a checkpoint every ``every`` steps, keeping the last ``keep`` files.

    ``path``: a directory (files ``checkpoint_<step>.h5`` in it) or a pattern containing ``{step}``
    (e.g. ``"out/ckpt_{step:09d}.npz"``). ``latest`` is the newest path written. Retention counts the
    checkpoints of the same pattern already on disk (a resumed run's earlier ones), newest steps kept.
    """

    def __init__(self, path, *, every: int = 10000, keep: int = 2, trigger=None):
        from ..triggers import Every
        if int(keep) < 1:
            raise ValueError(f"Checkpointer: keep={keep} must be >= 1")
        self.pattern = os.fspath(path) if "{step" in os.fspath(path) else os.path.join(os.fspath(path),
                                                                                       "checkpoint_{step:012d}.h5")
        self.trigger = trigger if trigger is not None else Every(steps=int(every))
        self.keep = int(keep)
        self.written = []
        self.latest = None
        self._scanned = False

    def existing(self) -> list[str]:
        """Checkpoint files on disk that match the pattern, oldest step first."""
        out = []
        for p in glob.glob(glob.escape(self._prefix()) + "*"):
            m = self._regex().fullmatch(p)
            if m and not p.endswith(".tmp"):
                out.append((int(m.group(1)), p))
        return [p for _, p in sorted(out)]

    def _prefix(self):
        return self.pattern[:self.pattern.index("{step")]

    def _regex(self):
        import re
        i = self.pattern.index("{step")
        j = self.pattern.index("}", i)
        return re.compile(re.escape(self.pattern[:i]) + r"(-?\d+)" + re.escape(self.pattern[j + 1:]))

    def _step_of(self, p) -> int:
        m = self._regex().fullmatch(p)
        return int(m.group(1)) if m else -1

    def attach(self, sim=None) -> None:
        self._scan()

    def _scan(self):
        if not self._scanned:
            self._scanned = True
            self.written = self.existing()
            if self.written:
                self.latest = self.written[-1]

    def __call__(self, sim) -> str:
        self._scan()
        p = save_checkpoint(sim, self.pattern.format(step=int(sim.step)))
        if p in self.written:
            self.written.remove(p)
        self.written.append(p)
        self.written.sort(key=self._step_of)
        self.latest = p
        while len(self.written) > self.keep:
            old = next(q for q in self.written if q != p)       # the oldest step, never the one just written
            self.written.remove(old)
            try:
                os.remove(old)
            except FileNotFoundError:
                pass
        return p

    def finalize(self, sim=None) -> None:
        pass

    @staticmethod
    def find_latest(directory) -> str | None:
        """Newest ``checkpoint_*.h5`` / ``.npz`` in ``directory`` (by step number), or None."""
        files = glob.glob(os.path.join(os.fspath(directory), "checkpoint_*.h5")) + glob.glob(
            os.path.join(os.fspath(directory), "checkpoint_*.npz"))
        if not files:
            return None
        return max(files, key=lambda p: int(os.path.basename(p).split("_")[1].split(".")[0]))
