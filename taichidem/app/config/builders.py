"""The scene builders of ``[scene] builder = ...``: :func:`box_scene`, the declared dimension of every
builder argument (:data:`BUILDER_UNITS`, what a number in ``[scene]`` means), and where each builder lives.
"""
from __future__ import annotations

import numpy as np


# ---------------------------------------------------------------------------------------------- builders
def box_scene(*, size, fill_height, material, psd, volume_fraction: float = 0.3, wall_material=None,
              periodic=(True, True, False), gravity=(0.0, 0.0, -9.81), seed: int = 0):
    """A box of powder settling on a floor: the test and tutorial scene.

    Parameters
    ----------
    size: (3,) box size [m]; the domain is [0, size].
    fill_height: height [m] of the region filled with particles (random sequential addition).
    material: particle :class:`~taichidem.Material`.
    psd: a :class:`~taichidem.psd.ParticleSizeDistribution`.
    volume_fraction: solid fraction of the filled region [-].
    wall_material: floor material (default: the particle material).
    periodic: three booleans.
    gravity: (3,) gravitational acceleration [m/s2].
    seed: random seed of the insertion.

    Returns the :class:`~taichidem.Scene` with a ``WallPlane`` named ``floor`` at z = 0.
    """
    from ... import Scene
    from ...geometry import WallPlane
    from ...insertion import fill_box
    size = np.asarray(size, float)
    per = tuple(bool(p) for p in periodic)
    sc = Scene(bounds=([0.0, 0.0, 0.0], size.tolist()), periodic=per, gravity=tuple(gravity))
    x, r = fill_box([0.0, 0.0, 0.0], [size[0], size[1], float(fill_height)], psd, volume_fraction=volume_fraction,
                    rng=seed, periodic=per)
    sc.add_particles(positions=x, radii=r, material=material)
    sc.add_wall(WallPlane(origin=[0.0, 0.0, 0.0], normal=[0.0, 0.0, 1.0]), material=wall_material or material,
                name="floor")
    return sc


#: Declared dimension of every argument of every scene builder (``[scene] builder = ...``): a unit
#: dimension of the table above (``"length"``: needs an explicit unit), ``"dimensionless"``, ``"count"``
#: or None (not a quantity: materials, the PSD, flags, option strings, seeds). This table, not the
#: builders' docstrings, says what a number in ``[scene]`` means; ``tests/test_config.py`` checks that it
#: covers every argument. A builder may carry its own table as ``fn.__arg_units__`` (then that is read).
BUILDER_UNITS = {
    "box": {"size": "length", "fill_height": "length", "material": None, "psd": None,
            "volume_fraction": "dimensionless", "wall_material": None, "periodic": None, "gravity": "acceleration",
            "seed": None},
    "blade": {"material": None, "psd": None, "gap": "length", "blade_speed": "velocity", "plate_length": "length",
              "width": "length", "heap_length": "length", "heap_height": "length", "heap_fraction": "dimensionless",
              "blade_thickness": "length", "blade_height": "length", "step_height": "length", "layers": "count",
              "layer_thickness": "length", "wall_material": None, "periodic": None, "substrate": None, "seed": None,
              "gravity": "acceleration", "gate": None, "overtravel": "length"},
    "roller": {"material": None, "psd": None, "gap": "length", "roller_speed": "velocity",
               "roller_diameter": "length", "angular_velocity": "angular_velocity", "plate_length": "length",
               "width": "length", "heap_length": "length", "heap_height": "length", "heap_fraction": "dimensionless",
               "layers": "count", "layer_thickness": "length", "wall_material": None, "periodic": None, "seed": None,
               "gravity": "acceleration", "gate": None, "feed": None, "dose_factor": "dimensionless",
               "piston_speed": "velocity"},
}
#: Where each builder lives: module and function names, the first that exists is used (the spreading
#: builders return a ``SpreadingStudy``; ``*_study`` is the name that says so, ``*_scene`` the older one).
_BUILDER_FUNCS = {"box": ("taichidem.app.config", ("box_scene",)),
                  "blade": ("taichidem.spreading", ("blade_study", "blade_scene")),
                  "roller": ("taichidem.spreading", ("roller_study", "roller_scene"))}


def _builder(name):
    import importlib
    mod, names = _BUILDER_FUNCS[name]
    m = importlib.import_module(mod)
    for fn in names:
        if hasattr(m, fn):
            return getattr(m, fn)
    raise AttributeError(f"{mod} has none of {names}")


def builder_units(name: str) -> dict:
    """Declared dimension of each argument of builder ``name`` (see :data:`BUILDER_UNITS`)."""
    fn = _builder(name)
    own = getattr(fn, "__arg_units__", None)
    return dict(own) if own is not None else dict(BUILDER_UNITS[name])


#: Scene builders for ``[scene] builder = ...``.
BUILDERS = tuple(BUILDER_UNITS)
