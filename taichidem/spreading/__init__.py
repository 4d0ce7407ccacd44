"""Spreading studies: a powder heap, a blade or roller recoater, a build plate, layers.

Frame: x is the spreading direction, y the width (periodic by default), z up. The build plate's top is
``z = 0`` from ``x = 0`` to ``x = plate_length``; the powder heap is generated on a feed plate ahead of
the recoater at ``x < 0`` (raised by ``step_height`` for the stepped bed of Amrapurkar's thesis and the GranOO IN718 paper). The
recoater's lower edge (blade) or lowest point (roller) sits ``gap`` above the build plate. Particles
pushed past the end of the plate fall off and leave the domain: they are removed and counted.

Typical use::

    study = taichidem.spreading.blade_study(material=steel, psd=psd.Normal(30e-6, 5e-6), gap=60e-6,
                                            blade_speed=0.05)
    result = study.run(model=taichidem.models.hertz_mindlin())
    print(result.metrics)
"""
from __future__ import annotations

import functools
import warnings

from .bed import SpreadingResult, _free_only, bed_metrics  # noqa: F401  (private names: old import paths)
from .builders import _add_gate, _check_pos, _common, blade_study, roller_study  # noqa: F401
from .demo import _files_written, demo_study, run_demo  # noqa: F401
from .recoater import RecoaterMotion
from .study import SpreadingStudy, _d_max, _fresh_position, _plain  # noqa: F401

__all__ = ["RecoaterMotion", "SpreadingStudy", "SpreadingResult", "blade_study", "roller_study", "blade_scene",
           "roller_scene", "demo_study", "run_demo", "bed_metrics"]


def _deprecated_alias(new, old: str):
    @functools.wraps(new)
    def alias(*args, **kwargs):
        warnings.warn(f"taichidem.spreading.{old} is deprecated: it returns a SpreadingStudy, and its name is "
                      f"{new.__name__}", DeprecationWarning, stacklevel=2)
        return new(*args, **kwargs)
    alias.__name__ = alias.__qualname__ = old
    alias.__doc__ = f"Deprecated alias of :func:`{new.__name__}` (emits a ``DeprecationWarning``)."
    return alias


blade_scene = _deprecated_alias(blade_study, "blade_scene")
roller_scene = _deprecated_alias(roller_study, "roller_scene")
