"""Study files: TOML configs validated strictly, turned into a Simulation with its outputs.

``load_config(path, overrides={"run.steps": 100})`` returns a :class:`Study`; ``study.build()`` returns
the :class:`~taichidem.Simulation` with the configured outputs attached (``study.operations``).

Rules
-----
* Unknown keys are errors (with a "did you mean" suggestion); wrong types are errors naming the key.
* Units: every value is SI. A number may be given bare in the unit of the table below, or as a string
  with an explicit unit, ``"50 um"``, ``"7.8 g/cm3"``, ``"200 GPa"``, ``"1 ms"``. **Lengths and times
  need an explicit unit** (``diameter = 50`` is an error: 50 m or 50 µm?), as do builder keyword
  arguments declared as lengths or times in :data:`BUILDER_UNITS` (the declared dimension of every
  builder argument; docstrings play no part in what a file means).

==================  ============  =================================================
quantity            bare number   accepted unit strings
==================  ============  =================================================
length              (unit req.)   m, cm, mm, um, µm, nm
time                (unit req.)   s, ms, us, µs, ns
density             kg/m3         kg/m3, kg/m^3, g/cm3
pressure / modulus  Pa            Pa, kPa, MPa, GPa
velocity            m/s           m/s, mm/s, um/s
acceleration        m/s2          m/s2, m/s^2
angular velocity    rad/s         rad/s, rpm, deg/s
angle               rad           rad, deg
surface energy      J/m2          J/m2, J/m^2, mJ/m2
stiffness, tension  N/m           N/m, mN/m
volume              m3            m3, m^3, mm3, um3, pl, nl
==================  ============  =================================================

Sections
--------
``[study]`` name, seed (int).  ``[runtime]`` arch, precision ("f32"/"f64"), cpu_threads.
``[materials.<name>]`` the fields of :class:`~taichidem.Material`.  ``[[pairs]]`` a, b and pair
overrides (``Scene.set_pair``).  ``[psd]`` ``type`` = Monodisperse | Normal | TruncatedNormal |
LogNormal | FromPercentiles | Tabulated | Discrete and that class's arguments (diameters with units).
``[model]`` slots normal, damping, tangential, rolling, twisting, cohesion: the ``name`` of a registered
term of that slot (``taichidem.models.registered_terms(slot)``) or ``{type = "...", <keyword options>}``
(cohesion: also a list).
``[scene]`` ``builder`` = "box" | "blade" | "roller" and the builder's keyword arguments (checked
against its signature: :func:`box_scene`, ``taichidem.spreading.blade_study`` / ``roller_study``); a
string naming a material becomes that :class:`Material`; ``psd`` defaults to the ``[psd]`` table.
``[simulation]`` dt ("auto" or a time), dt_fraction, skin, capacity, reserve, max_radius, impact_velocity,
guards (a mode "error"/"warn"/"off" for every run guard, or a table such as ``{ speed = "warn", start =
"relax" }``: ``taichidem.guards``).
``[run]`` steps or duration.  ``[output.hdf5]`` path, every_steps | every_time, precision, contacts,
compression, initial.  ``[output.checkpoint]`` directory, every_steps, keep, format ("h5"/"npz").
``[output] view = true`` or ``[output.view]`` enabled, host, port, every_steps, max_fps, allow_remote: the
live browser viewer of ``taichidem run`` (as ``--view``).
``[metrics]`` observables: names from :data:`OBSERVABLES` recorded in the HDF5 file.

Modules: :mod:`~taichidem.app.config.quantities` (units, :func:`parse_quantity`, :class:`ConfigError`),
:mod:`~taichidem.app.config.schema` (the keys of every section, :data:`OBSERVABLES`),
:mod:`~taichidem.app.config.builders` (:func:`box_scene`, :data:`BUILDER_UNITS`) and
:mod:`~taichidem.app.config.study` (:class:`Study`, :func:`load_config`, :func:`parse_override`); every
name is imported from ``taichidem.app.config``.
"""
from __future__ import annotations

from .builders import BUILDER_UNITS, BUILDERS, _builder, box_scene, builder_units
from .quantities import _SI, _UNIT_TO_DIM, ConfigError, parse_quantity
from .schema import OBSERVABLES, F, _check_table, _dim_of, _material_spec, _pair_spec
from .study import Study, _set, load_config, parse_override

__all__ = ["load_config", "Study", "ConfigError", "box_scene", "parse_quantity", "OBSERVABLES", "BUILDERS"]
