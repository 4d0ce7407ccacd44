"""Analytic walls. Each wall is defined in its body frame; a prescribed motion maps body to world
(``x_world = R x_body + t``). Contact geometry is evaluated in the body frame, so moving or rotating a
wall never rewrites its geometry.

An analytic wall exposes ``n_features`` contact features and a ``@ti.func feature(k, xb)`` that returns
``(gap, nb)``: the distance [m] from the wall surface to the sphere centre ``xb`` along the body-frame
unit normal ``nb`` (pointing from the wall into the free space). A sphere of radius r touches when
``gap < r`` (overlap ``δ = r - gap``).
"""

import math

import numpy as np
import taichi as ti

from .. import checks

__all__ = ["Wall", "WallPlane", "WallBox", "WallCylinder"]


def _vec(obj, name, value, unit="m", allow_inf=False):
    return checks.vector(obj, name, value, unit, allow_inf=allow_inf)


def _unit(obj, name, value):
    a = checks.vector(obj, name, value, "-", nonzero=True)
    return a / np.linalg.norm(a)


class Wall:
    """Base class of walls. ``name`` identifies the wall in outputs (set by ``Scene.add_wall``)."""
    kind = "analytic"
    n_features = 1

    def trimesh(self, extent=None):
        """A triangle mesh of the wall in its body frame [m] for viewers and exports (``extent``:
        (lo, hi) box used to cut infinite walls)."""
        raise NotImplementedError

    def describe(self) -> dict:
        d = {"type": type(self).__name__}
        for k, v in vars(self).items():
            if not k.startswith("_"):
                d[k] = v.tolist() if isinstance(v, np.ndarray) else v
        return d


@ti.data_oriented
class WallPlane(Wall):
    """Infinite plane through ``origin`` [m] with unit ``normal`` pointing into the powder side.

    A sphere acts with the plane while its centre lies within one radius on either side of the plane
    (a sphere that has passed more than its radius through it is no longer pushed back).
    """

    def __init__(self, *, origin, normal):
        self.origin = _vec("WallPlane", "origin", origin)
        self.normal = _unit("WallPlane", "normal", normal)
        self._n, self._o = [float(v) for v in self.normal], [float(v) for v in self.origin]

    @ti.func
    def feature(self, k: ti.template(), xb):
        n = ti.Vector(self._n)
        o = ti.Vector(self._o)
        return (xb - o).dot(n), n

    def trimesh(self, extent=None):
        import trimesh
        size = 1e-3 if extent is None else float(np.max(np.asarray(extent[1]) - np.asarray(extent[0])))
        n = self.normal
        u = np.cross(n, [1.0, 0, 0] if abs(n[0]) < 0.9 else [0, 1.0, 0])
        u /= np.linalg.norm(u)
        w = np.cross(n, u)
        c = self.origin if extent is None else self.origin + np.dot(
            0.5 * (np.asarray(extent[0]) + np.asarray(extent[1])) - self.origin, u) * u + np.dot(
            0.5 * (np.asarray(extent[0]) + np.asarray(extent[1])) - self.origin, w) * w
        v = np.array([c - size * u - size * w, c + size * u - size * w, c + size * u + size * w,
                      c - size * u + size * w])
        return trimesh.Trimesh(v, [[0, 1, 2], [0, 2, 3]], process=False)


@ti.data_oriented
class WallBox(Wall):
    """Axis-aligned box ``lo``..``hi`` [m] (body frame). ``inside=True``: particles are confined inside
    (six faces; an infinite bound, e.g. ``-inf``/``inf`` along a periodic axis, disables that face).
    ``inside=False``: a solid block (blade, plate); a sphere whose centre entered it is pushed out
    through the nearest face."""

    def __init__(self, *, lo, hi, inside: bool = True):
        self.lo = _vec("WallBox", "lo", lo, allow_inf=True)
        self.hi = _vec("WallBox", "hi", hi, allow_inf=True)
        if np.any(self.hi <= self.lo):
            checks.fail("WallBox", "hi", self.hi, "m", f"must exceed lo={self.lo.tolist()} on every axis")
        self.inside = bool(inside)
        self.n_features = 6 if self.inside else 1
        self._lo = [max(-1e30, float(v)) for v in self.lo]
        self._hi = [min(1e30, float(v)) for v in self.hi]

    @ti.func
    def feature(self, k: ti.template(), xb):
        big = 1e30
        lo = ti.Vector(self._lo)
        hi = ti.Vector(self._hi)
        gap = 0.0
        n = ti.Vector([0.0, 0.0, 0.0])
        if ti.static(self.inside):
            ax = ti.static(k // 2)
            if ti.static(k % 2 == 0):
                gap = xb[ax] - lo[ax]
                n[ax] = 1.0
            else:
                gap = hi[ax] - xb[ax]
                n[ax] = -1.0
        else:
            q = ti.max(lo, ti.min(xb, hi))
            d = xb - q
            dn = d.norm()
            if dn > 0:
                gap = dn
                n = d / dn
            else:   # centre inside the block: nearest face
                best = big
                for ax in ti.static(range(3)):
                    a = xb[ax] - lo[ax]
                    if a < best:
                        best = a
                        n = ti.Vector([0.0, 0.0, 0.0])
                        n[ax] = -1.0
                    b = hi[ax] - xb[ax]
                    if b < best:
                        best = b
                        n = ti.Vector([0.0, 0.0, 0.0])
                        n[ax] = 1.0
                gap = -best
        return gap, n

    def trimesh(self, extent=None):
        import trimesh
        lo, hi = self.lo.copy(), self.hi.copy()
        if extent is not None:
            lo = np.where(np.isinf(lo), np.asarray(extent[0], float), lo)
            hi = np.where(np.isinf(hi), np.asarray(extent[1], float), hi)
        box = trimesh.creation.box(extents=hi - lo)
        box.apply_translation(0.5 * (lo + hi))
        if self.inside:
            box.invert()
        return box


@ti.data_oriented
class WallCylinder(Wall):
    """Finite cylinder: centre ``center`` [m], unit ``axis``, ``radius`` [m], ``length`` [m] (``inf``:
    infinite, e.g. across a periodic width). ``inside=False``: a solid roller with flat caps (exact
    geometry: no faceting error); ``inside=True``: particles confined inside a tube (no caps)."""

    def __init__(self, *, center, axis, radius: float, length: float = math.inf, inside: bool = False):
        self.center = _vec("WallCylinder", "center", center)
        self.axis = _unit("WallCylinder", "axis", axis)
        radius = checks.number("WallCylinder", "radius", radius, "m", lo=0.0, lo_open=True)
        length = checks.number("WallCylinder", "length", length, "m", lo=0.0, lo_open=True, allow_inf=True)
        self.radius, self.length, self.inside = radius, length, bool(inside)
        self._c, self._a = [float(v) for v in self.center], [float(v) for v in self.axis]

    @ti.func
    def feature(self, k: ti.template(), xb):
        c = ti.Vector(self._c)
        a = ti.Vector(self._a)
        u = xb - c
        s = u.dot(a)
        rho = u - s * a
        rm = rho.norm()
        er = ti.Vector([0.0, 0.0, 0.0])
        if rm > 0:
            er = rho / rm
        else:
            er = ti.Vector([1.0, 0.0, 0.0]) - a[0] * a
            er = er.normalized()
        R = ti.static(self.radius)
        gap = 1e30
        n = er
        if ti.static(self.inside):
            gap = R - rm
            n = -er
        else:
            h = ti.static(0.5 * self.length if math.isfinite(self.length) else 1e30)
            sa = ti.abs(s)
            if sa <= h:
                gap = rm - R
                n = er
                if ti.static(math.isfinite(self.length)):
                    # inside the solid near a cap: nearer to the cap than to the mantle
                    if gap < 0 and (sa - h) > gap:
                        gap = sa - h
                        n = a if s > 0 else -a
            else:
                sg = 1.0 if s > 0 else -1.0
                if rm <= R:
                    gap = sa - h
                    n = sg * a
                else:
                    q = c + sg * h * a + R * er
                    d = xb - q
                    gap = d.norm()
                    n = d / gap
        return gap, n

    def trimesh(self, extent=None, sections: int = 64):
        import trimesh
        L = self.length
        if not math.isfinite(L):
            L = 1e-3 if extent is None else float(np.max(np.asarray(extent[1]) - np.asarray(extent[0])))
        cyl = trimesh.creation.cylinder(radius=self.radius, height=L, sections=sections)
        z = np.array([0, 0, 1.0])
        if not np.allclose(self.axis, z):
            cyl.apply_transform(trimesh.geometry.align_vectors(z, self.axis))
        cyl.apply_translation(self.center)
        if self.inside:
            cyl.invert()
        return cyl
