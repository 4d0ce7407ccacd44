"""taichidem: discrete element method for powder spreading in powder-bed additive manufacturing, on Taichi.

Public entry points: :func:`init`, :class:`Material`, :class:`Scene`, :class:`Simulation`,
:class:`Every`, :class:`Sleep`, :class:`RunGuardError`, :class:`StartStateError`, and the subpackages ``models``, ``geometry``, ``metrics``, ``io``.
"""
__version__ = "0.1.0"

from .runtime import init
from .materials import Material
from .scene import Scene
from .simulation import Simulation
from .triggers import Every, At
from .sleep import Sleep
from .guards import RunGuardError, StartStateError
from . import models, geometry

__all__ = ["init", "Material", "Scene", "Simulation", "Every", "At", "Sleep", "RunGuardError", "StartStateError", "models", "geometry", "__version__"]
