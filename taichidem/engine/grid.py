"""Cell grid and sort: the box, its periodic images, the cell of a position and the counting sort.

Owns the box geometry (``lo``, ``hi``, ``L``, ``periodic``), the cell grid (``nc`` cells of size
``cs`` [m] per axis, ``NC`` in all, plus one overflow cell ``NC`` for particles outside a non-periodic
box), the cell order (z innermost, then ``ax1``, ``ax0`` outermost), the neighbour-cell offsets, and the
fields of the sort: ``cell`` (each particle's cell), ``cell_start`` (CSR of the sorted order),
``cell_cur`` and ``perm`` (sorted position -> particle index). :meth:`CellGrid.k_sort` counting-sorts the
particles by cell, serially or with atomics and a block prefix sum (:meth:`CellGrid._xscan`); both give
the same permutation (within a cell, index order).
"""
import math

import taichi as ti

__all__ = ["CellGrid"]


class CellGrid:
    """Mixin of :class:`~taichidem.engine.Engine`: box, cells, minimum image and the cell sort."""

    def _init_box(self, lo, hi, periodic, cell_size: float):
        """Box ``lo``/``hi`` [m], periodic axes, and a grid of cells at least ``cell_size`` [m] wide."""
        self.lo = [float(v) for v in lo]
        self.hi = [float(v) for v in hi]
        self.L = [h - l for l, h in zip(self.lo, self.hi)]
        self.periodic = tuple(bool(p) for p in periodic)
        nc = [max(1, int(math.floor(Lk / cell_size))) for Lk in self.L]
        # keep the grid bounded in memory
        while nc[0] * nc[1] * nc[2] > 16_000_000:
            nc = [max(1, c // 2) for c in nc]
        self.nc = nc
        self.cs = [Lk / c for Lk, c in zip(self.L, nc)]
        self.NC = nc[0] * nc[1] * nc[2]
        offs = []
        for ax in range(3):
            if nc[ax] == 1:
                offs.append([0])
            elif nc[ax] == 2 and self.periodic[ax]:
                offs.append([0, 1])
            else:
                offs.append([-1, 0, 1])
        self.offs = offs
        # a non-periodic z axis of >= 3 cells: scan the three cells of a column as one range
        self.z_column = bool(self.options.z_column) and (not self.periodic[2]) and nc[2] >= 3
        self.z_offs = [0] if self.z_column else offs[2]
        # the cell order: z innermost (the z-column ranges), then ax1, then ax0 outermost. The coloured
        # half-list pass cuts the particle order into chunks along ax0, so ax0 is where the work should
        # be even: a scene periodic in y only (a spreading strip: recoater and heap move along x) has
        # y outermost, so that every chunk holds its share of the heap; otherwise x
        self.ax0, self.ax1 = (1, 0) if (self.periodic[1] and not self.periodic[0]) else (0, 1)

    def _init_sort_fields(self):
        """The per-particle cell and permutation fields."""
        N = self.N
        self.cell = ti.field(ti.i32, N)
        self.perm = ti.field(ti.i32, N)

    def _init_cell_fields(self):
        """The cell CSR (start and fill cursor) and the block sums of the prefix sum."""
        self.cell_start = ti.field(ti.i32, self.NC + 1)
        self.cell_cur = ti.field(ti.i32, self.NC + 1)
        self.scan_blk = ti.field(ti.i32, max(self.N, self.NC) // self.options.scan_block + 2)

    @ti.func
    def min_image(self, d):
        """The periodic image of the separation ``d`` [m] nearest to zero."""
        for ax in ti.static(range(3)):
            if ti.static(self.periodic[ax]):
                L = ti.static(self.L[ax])
                d[ax] -= L * ti.round(d[ax] / L)
        return d

    @ti.func
    def min_image_near(self, d):
        """:meth:`min_image` for the pair loop: the division runs only for components of at least half a
        box (pairs across a periodic boundary); the same result as :meth:`min_image` otherwise."""
        for ax in ti.static(range(3)):
            if ti.static(self.periodic[ax]):
                L = ti.static(self.L[ax])
                if ti.abs(d[ax]) >= ti.static(0.5 * self.L[ax]):
                    d[ax] -= L * ti.round(d[ax] / L)
        return d

    @ti.func
    def cell_coords(self, xa):
        """Integer cell coordinates of position ``xa`` [m] (wrapped, or clamped where not periodic) and
        1 if ``xa`` lies outside a non-periodic side of the box."""
        c = ti.Vector([0, 0, 0])
        out = 0
        for ax in ti.static(range(3)):
            q = ti.cast(ti.floor((xa[ax] - self.lo[ax]) / self.cs[ax]), ti.i32)
            if ti.static(self.periodic[ax]):
                q = q % self.nc[ax]
            else:
                if xa[ax] < self.lo[ax] or xa[ax] > self.hi[ax]:
                    out = 1
                q = ti.max(0, ti.min(q, self.nc[ax] - 1))
            c[ax] = q
        return c, out

    @ti.func
    def cell_id(self, c):
        """Index of cell ``c`` in the cell order (ax0 outermost, z innermost)."""
        return (c[ti.static(self.ax0)] * self.nc[ti.static(self.ax1)] + c[ti.static(self.ax1)]) * self.nc[2] + c[2]

    @ti.func
    def _xscan(self, arr: ti.template(), m):
        """Exclusive prefix sum of ``arr[0:m]`` in place (three parallel phases: serial scans of blocks
        of ``options.scan_block`` entries, a serial scan of the block sums, the offsets added); returns
        the total."""
        B = ti.static(self.options.scan_block)
        nb = (m + B - 1) // B
        for b in range(nb):
            acc = 0
            for i in range(b * B, ti.min((b + 1) * B, m)):
                v = arr[i]
                arr[i] = acc
                acc += v
            self.scan_blk[b] = acc
        tot = 0
        ti.loop_config(serialize=True)
        for b in range(nb):
            v = self.scan_blk[b]
            self.scan_blk[b] = tot
            tot += v
        for i in range(m):
            arr[i] += self.scan_blk[i // B]
        return tot

    @ti.func
    def _cell_assign(self, a):
        c, out = self.cell_coords(self.x[a])
        self.cell[a] = self.NC if out else self.cell_id(c)

    @ti.func
    def _count_sort(self, n):
        """Serial counting sort of particles 0..n-1 by ``cell`` into ``perm`` (``cell_start`` zeroed
        before): within a cell the particles keep their index order. Call it from a serial context."""
        for a in range(n):
            self.cell_start[self.cell[a]] += 1
        acc = 0
        for c in range(self.NC + 1):
            cnt = self.cell_start[c]
            self.cell_start[c] = acc
            self.cell_cur[c] = acc
            acc += cnt
        for a in range(n):
            c = self.cell[a]
            self.perm[self.cell_cur[c]] = a
            self.cell_cur[c] += 1

    @ti.kernel
    def k_sort(self) -> ti.i32:
        """Sort the particles by cell into ``perm``; returns the number inside the box (the particles
        in the overflow cell, sorted last, are removed by the caller)."""
        n = self.n_particles[None]
        ti.loop_config(serialize=self.serialize_light)
        for c in range(self.NC + 1):
            self.cell_start[c] = 0
        ti.loop_config(serialize=self.serialize_light)
        for a in range(n):
            self._cell_assign(a)
        if ti.static(self.parallel_rebuild):
            for a in range(n):
                ti.atomic_add(self.cell_start[self.cell[a]], 1)
            self._xscan(self.cell_start, self.NC + 1)
            for c in range(self.NC + 1):
                self.cell_cur[c] = self.cell_start[c]
            for a in range(n):
                slot = ti.atomic_add(self.cell_cur[self.cell[a]], 1)
                self.perm[slot] = a
            # the scatter order within a cell depends on thread timing: restore index order (cells
            # hold a handful of particles; insertion sort)
            for c in range(self.NC + 1):
                lo = self.cell_start[c]
                hi = self.cell_cur[c]
                for i in range(lo + 1, hi):
                    v = self.perm[i]
                    j = i - 1
                    while j >= lo:
                        if self.perm[j] > v:
                            self.perm[j + 1] = self.perm[j]
                            j -= 1
                        else:
                            break
                    self.perm[j + 1] = v
        else:
            ti.loop_config(serialize=True)
            for _ in range(1):
                self._count_sort(n)
        return self.cell_start[self.NC]
