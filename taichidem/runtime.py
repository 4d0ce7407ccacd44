"""Taichi runtime set-up. :func:`init` is the only place in taichidem that calls ``ti.init``."""
from __future__ import annotations

import os
import warnings

import taichi as ti

__all__ = ["init", "is_initialized", "real", "precision", "arch_name", "ensure_init"]

_ARCHES = ("cpu", "gpu", "cuda", "vulkan", "metal")
_state = {"initialized": False, "arch": None, "precision": None, "generation": 0}


def init(arch: str | None = None, precision: str = "f64", *, cpu_threads: int | None = None,
         debug: bool = False, offline_cache: bool = True, log_level: str = "warn",
         device_memory_GB: float | None = None, fast_math: bool = False) -> None:
    """Initialise the Taichi runtime for taichidem.

    Parameters
    ----------
    arch:
        ``"cpu"``, ``"gpu"`` (best available accelerator), ``"cuda"``, ``"vulkan"`` or ``"metal"``.
        ``None`` reads the environment variable ``TAICHIDEM_ARCH`` (default ``"cpu"``). Taichi's own
        ``TI_ARCH`` variable is ignored (it would silently override this choice).
    precision:
        ``"f64"`` (default) or ``"f32"``: the floating type of every particle and contact field.
    cpu_threads:
        Number of CPU threads (``None``: Taichi's default, all cores).
    fast_math:
        Let the compiler reassociate floating-point arithmetic (slightly faster). Off by default: then a
        CPU run is deterministic and a restart or a different split of ``run`` calls is bit-for-bit.

    Calling :func:`init` again resets Taichi: simulations created before become unusable.
    """
    if arch is None:
        arch = os.environ.get("TAICHIDEM_ARCH", "cpu")
    arch = str(arch).lower()
    if arch not in _ARCHES:
        raise ValueError(f"taichidem.init: arch={arch!r} is not one of {_ARCHES}")
    if precision not in ("f32", "f64"):
        raise ValueError(f"taichidem.init: precision={precision!r} must be 'f32' or 'f64'")
    if "TI_ARCH" in os.environ:
        warnings.warn("taichidem.init: ignoring TI_ARCH=%s (use TAICHIDEM_ARCH)" % os.environ["TI_ARCH"])
        del os.environ["TI_ARCH"]
    if _state["initialized"]:
        ti.reset()
    kwargs = dict(default_fp=ti.f64 if precision == "f64" else ti.f32, default_ip=ti.i32,
                  debug=debug, offline_cache=offline_cache, log_level=log_level, fast_math=bool(fast_math))
    if cpu_threads is not None:
        if int(cpu_threads) < 1:
            raise ValueError(f"taichidem.init: cpu_threads={cpu_threads} must be >= 1")
        kwargs["cpu_max_num_threads"] = int(cpu_threads)
    if device_memory_GB is not None:
        kwargs["device_memory_GB"] = float(device_memory_GB)
    ti_arch = {"cpu": ti.cpu, "gpu": ti.gpu, "cuda": ti.cuda, "vulkan": ti.vulkan, "metal": ti.metal}[arch]
    ti.init(arch=ti_arch, **kwargs)
    _state.update(initialized=True, arch=arch, precision=precision,
                  cpu_threads=int(cpu_threads) if cpu_threads is not None else (os.cpu_count() or 1))
    _state["generation"] += 1


def ensure_init() -> None:
    """Initialise with defaults (``TAICHIDEM_ARCH`` or cpu, float64) if :func:`init` was not called."""
    if not _state["initialized"]:
        init()


def cpu_threads() -> int:
    """Threads of the CPU backend (``cpu_threads`` of :func:`init`, default: all cores)."""
    ensure_init()
    return int(_state.get("cpu_threads") or 1)


def is_initialized() -> bool:
    return bool(_state["initialized"])


def precision() -> str:
    ensure_init()
    return _state["precision"]


def real():
    """The Taichi floating type chosen at :func:`init` (``ti.f32`` or ``ti.f64``)."""
    return ti.f64 if precision() == "f64" else ti.f32


def arch_name() -> str:
    ensure_init()
    return _state["arch"]


def generation() -> int:
    """Incremented by every :func:`init`; objects compiled under an older generation are stale."""
    return _state["generation"]
