"""Scene: the domain, the particles, the walls and their materials, before anything is compiled."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from . import checks
from .materials import Material, check_pair_override, mix

__all__ = ["Scene", "WallEntry"]


def _mesh_units():
    from .geometry.mesh import UNITS
    return UNITS


@dataclass
class WallEntry:
    """A wall in a scene: geometry, material, prescribed motion (``None``: static) and name."""
    wall: object
    material: Material
    motion: object = None
    name: str = ""


class Scene:
    """The simulation domain and its contents (SI units).

    Parameters
    ----------
    bounds: ``(lo, hi)``, two 3-vectors [m]. Particles leaving the domain along a non-periodic axis are
        removed (and counted); periodic axes wrap.
    periodic: three booleans, which axes are periodic.
    gravity: gravitational acceleration [m/s²].
    """

    def __init__(self, *, bounds, periodic=(False, False, False), gravity=(0.0, 0.0, -9.81)):
        try:
            nb = len(bounds)
        except TypeError:
            nb = -1
        if nb != 2:
            checks.fail("Scene", "bounds", bounds, "m", "must be (lo, hi), two 3-vectors")
        lo = checks.vector("Scene", "bounds lo", bounds[0], "m")
        hi = checks.vector("Scene", "bounds hi", bounds[1], "m")
        if np.any(hi <= lo):
            raise ValueError(f"Scene: bounds hi={hi.tolist()} [m] must exceed lo={lo.tolist()} on every axis")
        self.lo, self.hi = lo, hi
        self.periodic = checks.booleans("Scene", "periodic", periodic)
        self.gravity = checks.vector("Scene", "gravity", gravity, "m/s^2")
        self.materials: list[Material] = []
        self._pos, self._rad, self._vel, self._omg, self._mat, self._fixed = [], [], [], [], [], []
        self.walls: list[WallEntry] = []
        self.pair_overrides: dict = {}
        self.insert_materials: set = set()      # material indices declared for later insertion

    # materials -----------------------------------------------------------------------------------
    def _material_index(self, material: Material) -> int:
        if not isinstance(material, Material):
            checks.fail("Scene", "material", material, None, "must be a taichidem.Material", exc=TypeError)
        for k, m in enumerate(self.materials):
            if m.name == material.name:
                if m != material:
                    raise ValueError(f"Scene: two different materials are named {material.name!r}")
                return k
        self.materials.append(material)
        return len(self.materials) - 1

    def add_material(self, material: Material) -> int:
        """Declare a particle material that is not in the scene yet but will be inserted during the run
        (pouring, dosing): its contact pairs are compiled. Returns its index."""
        k = self._material_index(material)
        self.insert_materials.add(k)
        return k

    def set_pair(self, a: Material | str, b: Material | str, **properties) -> None:
        """Override mixed pair properties (e.g. ``friction=0.3``) for materials ``a`` and ``b``
        (particle–particle or particle–wall). Keys are the declared pair properties (``materials.PAIR_PROPERTIES``, units there)."""
        na = a.name if isinstance(a, Material) else str(a)
        nb = b.name if isinstance(b, Material) else str(b)
        for mat in (a, b):
            if isinstance(mat, Material):
                self._material_index(mat)
        checked = {k: check_pair_override(k, v, na, nb) for k, v in properties.items()}
        self.pair_overrides.setdefault(frozenset((na, nb)), {}).update(checked)

    def pair_properties(self):
        """Matrix (list of lists) of mixed :class:`~taichidem.materials.PairProperties`."""
        names = [m.name for m in self.materials]
        for key in self.pair_overrides:
            for nm in key:
                if nm not in names:
                    raise ValueError(f"Scene.set_pair: material {nm!r} is used by no particle or wall")
        return [[mix(a, b, self.pair_overrides.get(frozenset((a.name, b.name)))) for b in self.materials]
                for a in self.materials]

    # particles -----------------------------------------------------------------------------------
    def add_particles(self, *, positions, radii, material: Material, velocities=None,
                      angular_velocities=None, fixed: bool = False) -> np.ndarray:
        """Add spheres. ``positions`` (N,3) [m], ``radii`` (N,) or scalar [m], ``velocities`` (N,3) or one
        (3,) for all [m/s], ``angular_velocities`` (N,3) or (3,) [rad/s]. ``fixed=True`` makes them immobile (e.g. a rough
        substrate). Returns the indices of the new particles in the scene."""
        o = "Scene.add_particles"
        x = checks.array(o, "positions", positions, "m", shape=(None, 3))
        n = len(x)
        r = np.asarray(radii, dtype=float) if np.ndim(radii) else np.full(n, float(radii))
        r = checks.array(o, "radii", r, "m", shape=(n,), finite=False,
                         why=f"one per position, or one number for all; {n} positions")
        bad = ~(np.isfinite(r) & (r > 0))
        if bad.any():
            k = int(np.nonzero(bad)[0][0])
            checks.fail(o, f"radii[{k}]", float(r[k]), "m", "must be finite and > 0")
        for ax in range(3):
            if not self.periodic[ax]:
                out = (x[:, ax] < self.lo[ax]) | (x[:, ax] > self.hi[ax])
                if out.any():
                    k = int(np.nonzero(out)[0][0])
                    raise ValueError(f"Scene.add_particles: particle {k} position[{ax}]={x[k, ax]} [m] lies "
                                     f"outside the bounds [{self.lo[ax]}, {self.hi[ax]}]")
        why = f"one 3-vector per position, or one for all; {n} positions"
        if velocities is not None and np.shape(velocities) == (3,):
            velocities = np.tile(np.asarray(velocities, float), (n, 1))
        if angular_velocities is not None and np.shape(angular_velocities) == (3,):
            angular_velocities = np.tile(np.asarray(angular_velocities, float), (n, 1))
        v = np.zeros((n, 3)) if velocities is None else checks.array(o, "velocities", velocities, "m/s",
                                                                     shape=(n, 3), why=why)
        w = np.zeros((n, 3)) if angular_velocities is None else checks.array(
            o, "angular_velocities", angular_velocities, "rad/s", shape=(n, 3), why=why)
        mi = self._material_index(material)
        start = self.n_particles
        self._pos.append(x.copy()); self._rad.append(r); self._vel.append(v.copy()); self._omg.append(w.copy())
        self._mat.append(np.full(n, mi, np.int32)); self._fixed.append(np.full(n, bool(fixed)))
        return np.arange(start, start + n)

    @property
    def n_particles(self) -> int:
        return int(sum(len(a) for a in self._pos))

    def particle_arrays(self) -> dict:
        """Concatenated particle arrays: position, radius, velocity, angular_velocity, material, fixed."""
        cat = lambda lst, shape, dt: (np.concatenate(lst) if lst else np.zeros(shape, dt))  # noqa: E731
        return {"position": cat(self._pos, (0, 3), float), "radius": cat(self._rad, (0,), float),
                "velocity": cat(self._vel, (0, 3), float), "angular_velocity": cat(self._omg, (0, 3), float),
                "material": cat(self._mat, (0,), np.int32), "fixed": cat(self._fixed, (0,), bool)}

    # walls ---------------------------------------------------------------------------------------
    def add_wall(self, wall, *, material: Material, motion=None, name: str | None = None) -> WallEntry:
        """Add a wall (``geometry.WallPlane``, ``WallBox``, ``WallCylinder`` or ``WallMesh``) made of
        ``material``, optionally moving with a prescribed ``motion`` (``geometry.Motion*``)."""
        from .geometry.walls import Wall
        if not isinstance(wall, Wall):
            checks.fail("Scene.add_wall", "wall", wall, None, "must be a taichidem wall (geometry.WallPlane, "
                        "WallBox, WallCylinder or WallMesh)", exc=TypeError)
        if motion is not None and not hasattr(motion, "pose"):
            checks.fail("Scene.add_wall", "motion", motion, None, "must have a pose(time) method "
                        "(geometry.Motion*)", exc=TypeError)
        self._material_index(material)
        if getattr(wall, "kind", "") == "mesh":
            self._check_mesh_extent(wall)
        nm = name or f"{type(wall).__name__.lower()}{len(self.walls)}"
        if any(w.name == nm for w in self.walls):
            raise ValueError(f"Scene.add_wall: a wall named {nm!r} exists already")
        entry = WallEntry(wall, material, motion, nm)
        self.walls.append(entry)
        return entry

    #: a mesh larger than this many times the domain's largest side, or smaller than this fraction of
    #: it, draws a units warning (an STL in mm read as m is 1000x too large, one in m read as mm 1000x
    #: too small)
    MESH_EXTENT_LARGE = 50.0
    MESH_EXTENT_SMALL = 1.0 / 500.0

    def _check_mesh_extent(self, wall) -> None:
        import warnings
        ext = float(np.ptp(wall.vertices, axis=0).max())
        dom = float((self.hi - self.lo).max())
        ratio = ext / dom
        if ratio > self.MESH_EXTENT_LARGE or ratio < self.MESH_EXTENT_SMALL:
            how = (f"read with units={wall.units!r}" if getattr(wall, "units", None)
                   else "given in metres")
            warnings.warn(f"Scene.add_wall: mesh {getattr(wall, 'name', '')!r} extent={ext:.4g} [m] is {ratio:.3g} "
                          f"times the domain's largest side ({dom:.4g} m); it was {how}: check the units "
                          f"(WallMesh.from_stl(units=...): one of {sorted(_mesh_units())})", UserWarning, stacklevel=3)

    def describe(self) -> dict:
        return {"bounds": [self.lo.tolist(), self.hi.tolist()], "periodic": list(self.periodic),
                "gravity": self.gravity.tolist(), "n_particles": self.n_particles,
                "materials": [m.__dict__ | {} for m in self.materials],
                "walls": [{"name": w.name, "material": w.material.name, "geometry": w.wall.describe(),
                           "motion": repr(w.motion)} for w in self.walls]}
