"""Engine options: the choices of code path that do not change the physics, in one frozen object.

An :class:`EngineOptions` is fixed when the engine is built; the kernels read its values with
``ti.static`` (compiled in), never from module state. Every path an option selects gives the same
trajectories bit for bit as the default (the tests compare them); the defaults are the fastest paths.
Pass one to ``Simulation(..., engine_options=EngineOptions(...))``.
"""
from __future__ import annotations

import dataclasses

__all__ = ["EngineOptions"]


def _flag(name: str, value, allow_none: bool) -> None:
    if value is None and allow_none:
        return
    if not isinstance(value, bool):
        kind = "True, False or None" if allow_none else "True or False"
        raise ValueError(f"EngineOptions: {name}={value!r} must be {kind}")


def _int(name: str, value, minimum: int, unit: str) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"EngineOptions: {name}={value!r} [{unit}] must be an integer >= {minimum}")


@dataclasses.dataclass(frozen=True)
class EngineOptions:
    """Code-path choices of the engine (none changes the results; all are fixed at construction).

    Attributes
    ----------
    parallel_rebuild:
        Cell sort and prefix sums of a neighbour rebuild: ``True`` parallel (atomic counting sort,
        block scans), ``False`` serial; ``None`` (default): parallel on GPU backends, serial on the CPU
        (a serial counting sort of 1e6 particles is fast on one CPU core but slow on one GPU thread).
        Both give the same permutation and the same lists (within a cell, index order).
    half_list_atomics:
        Half list: ``True`` adds the reactions to the partners with float atomics, ``False`` runs the
        pair pass in two colours of chunks of the particle order (no two threads write one particle);
        ``None`` (default): atomics on GPU backends, chunks on the CPU.
    threaded_blocks:
        Half list in chunks on several CPU threads: ``True`` (default) runs each block of steps up to
        the next rebuild in one launch (``Engine.k_block_threaded``), ``False`` launches the per-step
        kernel ``Engine.k_step`` once per step.
    threaded_rebuild:
        With ``threaded_blocks`` on several CPU threads, the whole neighbour rebuild in one launch
        (``Engine.k_rebuild_threaded``): ``None`` (default) from ``threaded_rebuild_min``
        particles [particles] of capacity on, ``True``/``False`` always/never.
    threaded_rebuild_min:
        Capacity [particles] from which ``threaded_rebuild=None`` uses the one-launch rebuild
        (default 4000).
    scan_block:
        Entries [-] per serial block of the parallel prefix sum (default 1024).
    serial_light_below:
        CPU backend with several threads: the light loops (copies, the kick) run inline below this
        capacity [particles] (default 50,000): handing a loop to the thread pool costs more than the
        loop there. With one thread every loop runs inline.
    candidate_cache:
        Partners [per particle] kept from the counting scan of a rebuild for the fill (default 24;
        4 bytes each); longer rows are scanned again, with the same result.
    z_column:
        ``True`` (default): where z is not periodic, scan the cells z-1, z, z+1 of a column as one
        range of the cell order (same partners, same order); ``False``: cell by cell.
    """
    parallel_rebuild: bool | None = None
    half_list_atomics: bool | None = None
    threaded_blocks: bool = True
    threaded_rebuild: bool | None = None
    threaded_rebuild_min: int = 4000
    scan_block: int = 1024
    serial_light_below: int = 50_000
    candidate_cache: int = 24
    z_column: bool = True

    def __post_init__(self):
        _flag("parallel_rebuild", self.parallel_rebuild, True)
        _flag("half_list_atomics", self.half_list_atomics, True)
        _flag("threaded_blocks", self.threaded_blocks, False)
        _flag("threaded_rebuild", self.threaded_rebuild, True)
        _flag("z_column", self.z_column, False)
        _int("threaded_rebuild_min", self.threaded_rebuild_min, 0, "particles")
        _int("scan_block", self.scan_block, 1, "entries")
        _int("serial_light_below", self.serial_light_below, 0, "particles")
        _int("candidate_cache", self.candidate_cache, 1, "partners per particle")
