"""Taichi runtime set-up. :func:`init` is the only place in taichidem that calls ``ti.init``."""
from __future__ import annotations

import contextlib
import numbers
import os
import sys
import warnings

# Taichi prints a banner ("[Taichi] version ...") on import and "[Taichi] Starting on arch=..." on every
# ti.init, both to stdout, which must carry only results (JSON, tables). The banner is switched off by
# Taichi's own variable (unless the user set it); the arch line goes to stderr in init(). (Redirecting
# stdout during the import instead would make Taichi think it runs in a graphical shell and wrap every
# kernel call to flush a print buffer.)
os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "0")
import taichi as ti  # noqa: E402

__all__ = ["init", "is_initialized", "real", "precision", "arch_name", "ensure_init", "gfx_layout_pads", "is_gfx", "backend",
           "default_cpu_threads"]

_ARCHES = ("cpu", "gpu", "cuda", "vulkan", "metal")
_state = {"initialized": False, "arch": None, "precision": None, "generation": 0}


def init(arch: str | None = None, precision: str = "f64", *, cpu_threads: int | None = None,
         debug: bool = False, offline_cache: bool = True, log_level: str = "warn",
         device_memory_GB: float | None = None, fast_math: bool = False,
         fast_compile: bool | None = None) -> None:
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
        Number of CPU threads (``None``: :func:`default_cpu_threads`, the CPUs this process may run on,
        or ``TAICHIDEM_THREADS``).
    fast_math:
        Let the compiler reassociate floating-point arithmetic (slightly faster). Off by default: then a
        CPU run is deterministic and a restart or a different split of ``run`` calls is bit-for-bit.
    fast_compile:
        Skip Taichi's advanced IR optimisation passes: kernels compile about 35–40 % faster and run
        up to about 1.5–2× slower (measured on a 300- and a 5,000-sphere Hertz–Mindlin box on the CPU):
        worth it for short runs and tests, where compiling dominates, not for production runs. The
        arithmetic is the same (no reassociation). ``None`` reads ``TAICHIDEM_FAST_COMPILE``
        (``1``: on; default off); the test suite turns it on.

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
    if fast_compile is None:
        fc = os.environ.get("TAICHIDEM_FAST_COMPILE", "0").strip()
        if fc not in ("0", "1", ""):
            raise ValueError(f"taichidem.init: TAICHIDEM_FAST_COMPILE={fc!r} must be 0 or 1")
        fast_compile = fc == "1"
    kwargs = dict(default_fp=ti.f64 if precision == "f64" else ti.f32, default_ip=ti.i32,
                  debug=debug, offline_cache=offline_cache, log_level=log_level, fast_math=bool(fast_math),
                  advanced_optimization=not bool(fast_compile))
    if cpu_threads is None:
        cpu_threads = default_cpu_threads()
    if isinstance(cpu_threads, bool) or not isinstance(cpu_threads, numbers.Integral) or cpu_threads < 1:
        raise ValueError(f"taichidem.init: cpu_threads={cpu_threads!r} must be an integer >= 1 (threads)")
    kwargs["cpu_max_num_threads"] = int(cpu_threads)
    if device_memory_GB is not None:
        kwargs["device_memory_GB"] = float(device_memory_GB)
    ti_arch = {"cpu": ti.cpu, "gpu": ti.gpu, "cuda": ti.cuda, "vulkan": ti.vulkan, "metal": ti.metal}[arch]
    if arch != "cpu":
        _install_gfx_padding()          # a no-op unless the backend is a gfx one (see below)
    _pad_patch["pads"] = []
    with contextlib.redirect_stdout(sys.stderr):
        ti.init(arch=ti_arch, **kwargs)
    _state.update(initialized=True, arch=arch, precision=precision, cpu_threads=int(cpu_threads))
    _state["generation"] += 1


def default_cpu_threads() -> int:
    """CPU threads for a run when none are given: ``TAICHIDEM_THREADS`` if set (an integer >= 1), else
    the CPUs of this process's affinity mask (``os.sched_getaffinity``: what ``taskset``, cgroups' cpusets
    and batch schedulers grant), lowered to ``SLURM_CPUS_PER_TASK`` when that is set and smaller. A thread
    count above the CPUs a job owns makes Taichi's threads wait at every barrier for ones that are not
    running."""
    env = os.environ.get("TAICHIDEM_THREADS", "").strip()
    if env:
        try:
            n = int(env)
        except ValueError:
            n = 0
        if n < 1:
            raise ValueError(f"taichidem: TAICHIDEM_THREADS={env!r} must be an integer >= 1 (threads)")
        return n
    try:
        n = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):         # not on Linux
        n = os.cpu_count() or 1
    slurm = os.environ.get("SLURM_CPUS_PER_TASK", "").strip()
    if slurm.isdigit() and int(slurm) >= 1:
        n = min(n, int(slurm))
    return max(1, n)


# ---------------------------------------------------------------------------------------------------------
# Field layout on the gfx (SPIR-V) backends: Vulkan, Metal, OpenGL/GLES, DX11.
#
# Taichi 1.7's SPIR-V struct compiler packs the children of an SNode-tree root (one dense block per field)
# sorted by byte size and with no alignment padding, while a kernel computes an element's index from its
# byte offset with a right shift by log2(element size) that truncates. A field whose block starts at an
# offset that is not a multiple of its element size is therefore read and written one element too low,
# overlapping the last element(s) of the block before it (taichi-dev/taichi#8803; same for an i32 field
# after an odd-length i8 field). Reads and writes of the misplaced field agree, so the corruption shows
# in its neighbour: in taichidem the f64 ``inv_I`` field's first element overwrote the last entry of
# ``cell_start`` (3 i32 entries, 12 bytes), the neighbour rows lost their partners and two spheres met
# with no force (issue 23). CUDA and the CPU (LLVM layouts) align every field and are not affected.
#
# The fix, here once for every field of the project (and of anyone else in the process): before a field
# tree is finalised on a gfx backend, every dense block under its root gets padding places in its cell
# so that (a) each size class of the cell's members starts at a multiple of its size and (b) the block's
# byte size is a multiple of 8. Then every block starts at a multiple of 8 whatever the size-sorted order,
# and every element is aligned. Padding never changes a field's shape or values; blocks that are already
# multiples of 8 (f64 fields, or i32 fields of an even length: the engine rounds its capacities up to a
# multiple of 8 on these backends) get none.
#
# A second hazard of the same backends, not fixed here but avoided in the kernels: a value computed at the
# top level of a kernel (outside its parallel loops) and used inside one is passed through the kernel's
# global temporaries, which Taichi 1.7 also packs without alignment. A float64 *vector* built there from
# runtime values (arguments, field reads) after a 4-byte temporary (``n = self.n_particles[None]``) lands
# at an offset that is not a multiple of 8, and the whole kernel then writes nothing through lavapipe
# (indexing single components still works; constant vectors are re-created in each loop and are safe).
# This once silenced every running guard on Vulkan. Kernels build such vectors inside their loops;
# ``tests/test_gpu_path.py::test_no_kernel_builds_a_runtime_vector_before_its_parallel_loops`` checks the
# package's source for the pattern.
_GFX_ARCHES = ("vulkan", "metal", "opengl", "gles", "dx11", "dx12")
_pad_patch = {"installed": False, "pads": []}


def is_gfx() -> bool:
    """True when the running Taichi backend is a gfx (SPIR-V) one: Vulkan, Metal, OpenGL, DX11 (also when
    ``arch="gpu"`` picked one of them)."""
    from taichi.lang import impl
    try:
        return impl.current_cfg().arch.name in _GFX_ARCHES
    except Exception:                                  # pragma: no cover - no runtime
        return False


def gfx_layout_pads(sizes, cells):
    """Padding for one dense block of ``cells`` cells whose cell holds places of the byte sizes ``sizes``
    (the SPIR-V struct compiler sorts them by size, ascending, and packs them). Returns the byte sizes of
    the padding places to add to the cell: after them each size class starts at a multiple of its size,
    the cell's stride is a multiple of its largest member, and ``stride * cells`` is a multiple of 8."""
    sizes = [int(z) for z in sizes]
    if not sizes:
        return []
    pads = []
    cnt = {z: sizes.count(z) for z in (1, 2, 4, 8)}
    big = max(sizes)
    off = 0                              # end of the classes placed so far
    for z in (1, 2, 4, 8):
        if cnt[z]:
            while off % z:
                # the largest power of two below z that divides off, of a size the cell already has (or
                # 4: every device stores 32-bit words): it joins the class of its size (empty, or the
                # last one placed), so it moves no class already placed
                q = next(q for q in (4, 2, 1) if q < z and off % q == 0 and (q == 4 or cnt[q]))
                pads.append(q)
                off += q
            off += z * cnt[z]
    stride = off
    while stride % big != 0 or (stride * int(cells)) % 8 != 0:
        pads.append(big)
        stride += big
    return pads


def _pad_tree(root_ptr) -> None:
    from taichi._lib import core as _core
    from taichi.lang import impl
    for i in range(root_ptr.get_num_ch()):
        blk = root_ptr.get_ch(i)
        if blk.type != _core.SNodeType.dense:
            continue
        kids = [blk.get_ch(k) for k in range(blk.get_num_ch())]
        if not kids or not all(k.is_place() for k in kids):
            continue                      # nested blocks: not used by taichidem, left as they are
        cells = 1
        for ax in range(blk.num_active_indices()):
            cells *= int(blk.get_shape_along_axis(ax))
        sizes = [int(_core.data_type_size(k.data_type())) for k in kids]
        # padding of a size the cell has takes that member's type (a device storing f64 or i8 members
        # supports them); otherwise i32 (pads of size 1, 2 or 8 only occur next to members of that size)
        types = {4: ti.i32}
        types.update({z: k.data_type() for z, k in zip(sizes, kids)})
        for z in gfx_layout_pads(sizes, cells):
            x, _, _ = impl.create_field_member(types[z], "_gfx_pad", False, False)
            blk.place(x.ptr, (), -1)
            _pad_patch["pads"].append(x)


def _install_gfx_padding() -> None:
    if _pad_patch["installed"]:
        return
    from taichi._snode.fields_builder import FieldsBuilder
    original = FieldsBuilder._finalize

    def _finalize(self, raise_warning, compile_only):
        if not self.finalized and is_gfx():
            _pad_tree(self.ptr)
        return original(self, raise_warning, compile_only)

    FieldsBuilder._finalize = _finalize
    _pad_patch["installed"] = True


def backend() -> str:
    """The backend Taichi actually runs on (``"x64"``, ``"arm64"``, ``"cuda"``, ``"vulkan"``, ``"metal"``, ...):
    Taichi falls back to the CPU, with a warning only, when the requested accelerator is missing."""
    ensure_init()
    from taichi.lang import impl
    return impl.current_cfg().arch.name


def ensure_init() -> None:
    """Initialise with defaults (``TAICHIDEM_ARCH`` or cpu, float64) if :func:`init` was not called."""
    if not _state["initialized"]:
        init()


def cpu_threads() -> int:
    """Threads of the CPU backend (``cpu_threads`` of :func:`init`, default :func:`default_cpu_threads`)."""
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
