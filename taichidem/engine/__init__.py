"""The Taichi engine: particle state, neighbour search, contact evaluation and velocity Verlet.

The engine is one ``@ti.data_oriented`` class, :class:`Engine`, composed of rooms (mixins), each in a
module of its own:

* :mod:`.particles` (``ParticleStore``): the per-particle fields, the count, the permutation by cell.
* :mod:`.grid` (``CellGrid``): box, periodic images, cells and the counting sort by cell.
* :mod:`.neighbours` (``NeighbourList``, ``NeighbourBuild``): the neighbour entries with contact
  history, their capacity and growth, and the rebuild (count, fill, history carried over).
* :mod:`.contacts` (``ContactPass``): particle-particle contacts over the rows, full and half list.
* :mod:`.wall_contact` (``WallContact``): analytic and mesh wall contacts, wall poses and reactions.
* :mod:`.integrator` (``Integrator``): forces per particle, half kicks, drift, displacement test.
* :mod:`.drivers` (``BlockDrivers``): one step or one block of steps per launch.
* :mod:`.scheduling` (``Scheduling``, ``PathChooser``): CPU threads, persistent tasks, path choice.
* :mod:`.options` (``EngineOptions``): the code-path choices, fixed at construction.
"""
from .core import Engine
from .neighbours import NeighbourList
from .options import EngineOptions
from .scheduling import BlockPath, PathChooser

__all__ = ["Engine", "EngineOptions", "NeighbourList", "PathChooser", "BlockPath"]
