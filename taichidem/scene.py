"""Scene: the domain, the particles, the walls and their materials, before anything is compiled."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .materials import Material, check_pair_override, mix

__all__ = ["Scene", "WallEntry"]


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
        lo, hi = (np.asarray(b, dtype=float).reshape(3) for b in bounds)
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise ValueError(f"Scene: bounds={bounds!r} [m] must be finite")
        if np.any(hi <= lo):
            raise ValueError(f"Scene: bounds hi={hi.tolist()} must exceed lo={lo.tolist()} [m] on every axis")
        self.lo, self.hi = lo, hi
        per = tuple(bool(p) for p in periodic)
        if len(per) != 3:
            raise ValueError(f"Scene: periodic={periodic!r} must be three booleans")
        self.periodic = per
        g = np.asarray(gravity, dtype=float).reshape(-1)
        if g.shape != (3,) or not np.all(np.isfinite(g)):
            raise ValueError(f"Scene: gravity={gravity!r} must be three finite numbers [m/s^2]")
        self.gravity = g
        self.materials: list[Material] = []
        self._pos, self._rad, self._vel, self._omg, self._mat, self._fixed = [], [], [], [], [], []
        self.walls: list[WallEntry] = []
        self.pair_overrides: dict = {}
        self.insert_materials: set = set()      # material indices declared for later insertion

    # materials -----------------------------------------------------------------------------------
    def _material_index(self, material: Material) -> int:
        if not isinstance(material, Material):
            raise TypeError(f"Scene: material={material!r} must be a taichidem.Material")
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
        (particle–particle or particle–wall). Keys are those of ``materials.MIXING_RULES``."""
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
        """Add spheres. ``positions`` (N,3) [m], ``radii`` (N,) or scalar [m], ``velocities`` (N,3) [m/s],
        ``angular_velocities`` (N,3) [rad/s]. ``fixed=True`` makes them immobile (e.g. a rough
        substrate). Returns the indices of the new particles in the scene."""
        x = np.asarray(positions, dtype=float)
        if x.ndim != 2 or x.shape[1] != 3:
            raise ValueError(f"Scene.add_particles: positions must have shape (N, 3) [m], got {x.shape}")
        n = len(x)
        r = np.broadcast_to(np.asarray(radii, dtype=float), (n,)).copy()
        if not np.all(np.isfinite(x)):
            raise ValueError("Scene.add_particles: positions [m] must be finite")
        if np.any(~np.isfinite(r)) or np.any(r <= 0):
            bad = r[~(np.isfinite(r) & (r > 0))][0]
            raise ValueError(f"Scene.add_particles: radii must be finite and > 0 [m], got {bad}")
        for ax in range(3):
            if not self.periodic[ax]:
                out = (x[:, ax] < self.lo[ax]) | (x[:, ax] > self.hi[ax])
                if out.any():
                    k = int(np.nonzero(out)[0][0])
                    raise ValueError(f"Scene.add_particles: particle {k} position[{ax}]={x[k, ax]} [m] lies "
                                     f"outside the bounds [{self.lo[ax]}, {self.hi[ax]}]")
        v = np.zeros((n, 3)) if velocities is None else np.asarray(velocities, float).reshape(n, 3)
        w = np.zeros((n, 3)) if angular_velocities is None else np.asarray(angular_velocities, float).reshape(n, 3)
        if not (np.all(np.isfinite(v)) and np.all(np.isfinite(w))):
            raise ValueError("Scene.add_particles: velocities [m/s] and angular_velocities [rad/s] must be finite")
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
            raise TypeError(f"Scene.add_wall: {wall!r} is not a taichidem wall")
        if motion is not None and not hasattr(motion, "pose"):
            raise TypeError(f"Scene.add_wall: motion={motion!r} has no pose(time) method")
        self._material_index(material)
        nm = name or f"{type(wall).__name__.lower()}{len(self.walls)}"
        if any(w.name == nm for w in self.walls):
            raise ValueError(f"Scene.add_wall: a wall named {nm!r} exists already")
        entry = WallEntry(wall, material, motion, nm)
        self.walls.append(entry)
        return entry

    def describe(self) -> dict:
        return {"bounds": [self.lo.tolist(), self.hi.tolist()], "periodic": list(self.periodic),
                "gravity": self.gravity.tolist(), "n_particles": self.n_particles,
                "materials": [m.__dict__ | {} for m in self.materials],
                "walls": [{"name": w.name, "material": w.material.name, "geometry": w.wall.describe(),
                           "motion": repr(w.motion)} for w in self.walls]}
