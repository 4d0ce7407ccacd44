"""What the run-file writer, reader and repair share: the package versions and git revision recorded in a
run, JSON of parameters (:func:`to_json`), :class:`OutputError` and the full-disk test, the lists of
per-particle fields.
"""
from __future__ import annotations

import json
import os
import subprocess
from importlib import metadata as _md

import h5py
import numpy as np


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

def _remove(p):
    try:
        os.remove(p)
    except FileNotFoundError:
        pass
