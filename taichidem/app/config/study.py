"""A validated study: :class:`Study` (materials, PSD, model, scene, simulation, outputs, built into a
:class:`~taichidem.Simulation`), :func:`load_config` for a TOML file or dict and :func:`parse_override` for
``--set key=value``.
"""
from __future__ import annotations

import copy
import difflib
import inspect
import math
import os

try:
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    import tomli as tomllib

from .builders import BUILDERS, _builder, builder_units
from .quantities import ConfigError, _QRE, _UNIT_TO_DIM, parse_quantity
from .schema import (F, OBSERVABLES, _CKPT, _HDF5, _METRICS, _MISSING, _PSD_LENGTHS, _RUN, _RUNTIME, _SECTIONS,
                     _SIM, _STUDY, _VIEW, _check_table, _material_spec, _pair_spec)


# ---------------------------------------------------------------------------------------------- Study
def _is_bare_number(v) -> bool:
    if isinstance(v, list):
        return any(_is_bare_number(x) for x in v)
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _suggest(key, options):
    near = difflib.get_close_matches(key, list(options), n=1)
    return f" (did you mean {near[0]!r}?)" if near else ""


class Study:
    """A validated study. Attributes: ``config`` (resolved, SI, JSON-able), ``materials``, ``psd``,
    ``model``, ``steps`` (run length in steps once built), ``seed``, ``path``. ``build()`` makes the
    Simulation; ``operations`` are the outputs it attached (writer, checkpointer)."""

    def __init__(self, raw: dict, *, path=None):
        self.path = path
        self.base_dir = os.path.dirname(os.path.abspath(path)) if path else os.getcwd()
        self.raw = copy.deepcopy(raw)
        self.operations = []
        self.writer = None
        self.checkpointer = None
        self._validate(raw)

    # ---------------------------------------------------------------- validation
    def _validate(self, raw):
        for sec in raw:
            if sec not in _SECTIONS:
                raise ConfigError(f"{sec}: unknown section{_suggest(sec, _SECTIONS)}; sections: {sorted(_SECTIONS)}")
        cfg = {"study": _check_table(raw.get("study", {}), _STUDY, "study"),
               "runtime": _check_table(raw.get("runtime", {}), _RUNTIME, "runtime")}
        self.seed = cfg["study"]["seed"]
        from ...materials import Material
        mats = raw.get("materials")
        if not isinstance(mats, dict) or not mats:
            raise ConfigError("materials: at least one [materials.<name>] table is required")
        cfg["materials"] = {}
        self.materials = {}
        for name, tab in mats.items():
            vals = _check_table(tab, _material_spec(), f"materials.{name}")
            cfg["materials"][name] = vals
            try:
                self.materials[name] = Material(name=name, **vals)
            except (TypeError, ValueError) as e:
                raise ConfigError(f"materials.{name}: {e}") from None
        cfg["pairs"] = []
        pairs = raw.get("pairs", [])
        if not isinstance(pairs, list):
            raise ConfigError("pairs: expected an array of tables [[pairs]]")
        pspec = {"a": F("str", choices=tuple(self.materials)), "b": F("str", choices=tuple(self.materials))}
        pspec.update(_pair_spec())
        for i, p in enumerate(pairs):
            vals = _check_table(p, pspec, f"pairs[{i}]")
            cfg["pairs"].append({k: v for k, v in vals.items() if v is not None})
        cfg["psd"] = self._psd(raw.get("psd"))
        cfg["model"] = self._model(raw.get("model", {}))
        cfg["simulation"] = _check_table(raw.get("simulation", {}), _SIM, "simulation")
        if cfg["simulation"]["guards"] is not None:
            from ...guards import parse_guards
            try:
                parse_guards(cfg["simulation"]["guards"], "simulation.guards")
            except ValueError as e:
                raise ConfigError(str(e)) from None
        dt = cfg["simulation"]["dt"]
        if dt != "auto":
            cfg["simulation"]["dt"] = F("float", "time", lo=0, lo_open=True).convert(dt, "simulation.dt")
        cfg["run"] = _check_table(raw.get("run", {}), _RUN, "run")
        if (cfg["run"]["steps"] is None) == (cfg["run"]["duration"] is None):
            raise ConfigError("run: give exactly one of run.steps or run.duration")
        out = raw.get("output", {})
        if not isinstance(out, dict):
            raise ConfigError("output: expected a table")
        for k in out:
            if k not in ("hdf5", "checkpoint", "view"):
                raise ConfigError(f"output.{k}: unknown output{_suggest(k, ('hdf5', 'checkpoint', 'view'))}")
        cfg["output"] = {}
        if "hdf5" in out:
            h = _check_table(out["hdf5"], _HDF5, "output.hdf5")
            if h["every_steps"] is not None and h["every_time"] is not None:
                raise ConfigError("output.hdf5: give only one of every_steps or every_time")
            if h["every_steps"] is None and h["every_time"] is None:
                h["every_steps"] = 1000
            cfg["output"]["hdf5"] = h
        if "checkpoint" in out:
            c = _check_table(out["checkpoint"], _CKPT, "output.checkpoint")
            if c["every_steps"] is None:
                raise ConfigError("output.checkpoint.every_steps: required key is missing")
            cfg["output"]["checkpoint"] = c
        if "view" in out:                # live viewer of `taichidem run`: view = true, or a table
            v = out["view"]
            if isinstance(v, bool):
                v = {"enabled": v}
            v = _check_table(v, _VIEW, "output.view")
            if v["enabled"]:
                cfg["output"]["view"] = v
        m = _check_table(raw.get("metrics", {}), _METRICS, "metrics")
        obs = m["observables"]
        if not isinstance(obs, list) or not all(isinstance(o, str) for o in obs):
            raise ConfigError(f"metrics.observables: expected a list of names, got {obs!r}")
        for o in obs:
            if o not in OBSERVABLES:
                raise ConfigError(f"metrics.observables: unknown observable {o!r}{_suggest(o, OBSERVABLES)}; "
                                  f"known: {sorted(OBSERVABLES)}")
        cfg["metrics"] = m
        cfg["scene"] = self._scene(raw.get("scene"))
        self.config = cfg
        self.seed = cfg["study"]["seed"]

    def _psd(self, tab):
        if tab is None:
            self.psd = None
            return None
        from ... import psd as psdmod
        classes = {k: getattr(psdmod, k) for k in ("Monodisperse", "Normal", "TruncatedNormal", "LogNormal",
                                                   "FromPercentiles", "Tabulated", "Discrete")}
        if not isinstance(tab, dict) or "type" not in tab:
            raise ConfigError(f"psd.type: required key is missing; one of {sorted(classes)}")
        t = tab["type"]
        if t not in classes:
            raise ConfigError(f"psd.type: {t!r} is not one of {sorted(classes)}{_suggest(str(t), classes)}")
        cls = classes[t]
        params = [p for p in inspect.signature(cls).parameters.values() if not p.name.startswith("_")]
        spec = {"type": F("str")}
        for p in params:
            d = _MISSING if p.default is inspect.Parameter.empty else p.default
            if p.name in _PSD_LENGTHS:
                spec[p.name] = F("float", "length", default=d, lo=0, lo_open=True, allow_inf=p.name == "hi")
            elif p.name == "diameters":
                spec[p.name] = F("floats", "length", default=d, lo=0, lo_open=True)
            elif p.name == "cumulative_fraction":
                spec[p.name] = F("floats", default=d, lo=0, hi=1)
            elif p.name == "fractions":
                spec[p.name] = F("floats", default=d, lo=0, lo_open=True, hi=1)
            elif p.name in ("basis", "method"):
                spec[p.name] = F("str", default=d)
            else:
                spec[p.name] = F("float", default=d)
        vals = _check_table(tab, spec, "psd")
        kw = {k: v for k, v in vals.items() if k != "type" and not (v is None and spec[k].default is None)}
        for k in ("diameters", "cumulative_fraction", "fractions"):
            if k in kw:
                kw[k] = tuple(kw[k])
        try:
            self.psd = cls(**kw)
        except (TypeError, ValueError) as e:
            raise ConfigError(f"psd: {e}") from None
        return vals

    def _term(self, slot, value, where):
        from ...models import registered_terms
        if isinstance(value, str):
            value = {"type": value}
        if not isinstance(value, dict) or "type" not in value:
            raise ConfigError(f"{where}: expected a class name or a table with 'type', got {value!r}")
        known = registered_terms(slot)
        names = list(known)
        t = value["type"]
        if t not in names:
            raise ConfigError(f"{where}.type: {t!r} is not a {slot} term{_suggest(str(t), names)}; choose from {names}")
        cls = known[t]
        sig = inspect.signature(cls.__init__)
        params = {p.name: p for p in sig.parameters.values() if p.name != "self"}
        kw = {}
        for k, v in value.items():
            if k == "type":
                continue
            if k not in params:
                raise ConfigError(f"{where}.{k}: {t} has no option {k!r}{_suggest(k, params)}; options: {sorted(params)}")
            d = params[k].default
            if isinstance(d, bool) and not isinstance(v, bool):
                raise ConfigError(f"{where}.{k}: expected true or false, got {v!r}")
            if isinstance(d, (int, float)) and not isinstance(d, bool) and (isinstance(v, bool) or not isinstance(v, (int, float))):
                raise ConfigError(f"{where}.{k}: expected a number, got {v!r}")
            if isinstance(d, str) and not isinstance(v, str):
                raise ConfigError(f"{where}.{k}: expected a string, got {v!r}")
            kw[k] = v
        try:
            return cls(**kw), {"type": t, **kw}
        except (TypeError, ValueError) as e:
            raise ConfigError(f"{where}: {e}") from None

    def _model(self, tab):
        from ...models import SLOTS, ContactModel
        if not isinstance(tab, dict):
            raise ConfigError("model: expected a table")
        slots = tuple(s for s in SLOTS if s != "cohesion") + ("cohesion",)
        for k in tab:
            if k not in slots:
                raise ConfigError(f"model.{k}: unknown slot{_suggest(k, slots)}; slots: {list(slots)}")
        tab = dict(tab)
        if not tab:
            tab = {"normal": "NormalHertz", "damping": "DampingRestitution", "tangential": "TangentialMindlin"}
        if "normal" not in tab:
            raise ConfigError("model.normal: required key is missing (e.g. \"NormalHertz\")")
        kw, desc = {}, {}
        for slot in slots[:-1]:
            if slot in tab:
                kw[slot], desc[slot] = self._term(slot, tab[slot], f"model.{slot}")
        coh = tab.get("cohesion", [])
        coh = coh if isinstance(coh, list) else [coh]
        terms = [self._term("cohesion", c, f"model.cohesion[{i}]") for i, c in enumerate(coh)]
        if terms:
            kw["cohesion"] = tuple(t for t, _ in terms)
        desc["cohesion"] = [d for _, d in terms]
        try:
            self.model = ContactModel(**kw)
        except (TypeError, ValueError) as e:
            raise ConfigError(f"model: {e}") from None
        return desc

    def _scene(self, tab):
        if not isinstance(tab, dict) or "builder" not in tab:
            raise ConfigError(f"scene.builder: required key is missing; one of {list(BUILDERS)}")
        b = tab["builder"]
        if b not in BUILDERS:
            raise ConfigError(f"scene.builder: {b!r} is not one of {list(BUILDERS)}{_suggest(str(b), BUILDERS)}")
        try:
            fn = _builder(b)
        except (ImportError, AttributeError) as e:
            raise ConfigError(f"scene.builder: builder {b!r} is not available ({e})") from None
        sig = inspect.signature(fn)
        params = {p.name: p for p in sig.parameters.values() if p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD)}
        units = builder_units(b)
        kw, resolved = {}, {"builder": b}
        for k, v in tab.items():
            if k == "builder":
                continue
            if k not in params:
                raise ConfigError(f"scene.{k}: {fn.__name__}() has no argument {k!r}{_suggest(k, params)}; "
                                  f"arguments: {sorted(params)}")
            if k not in units and _is_bare_number(v):
                raise ConfigError(f"scene.{k}={v!r}: {fn.__name__}() argument {k!r} has no declared unit "
                                  f"(app.config.BUILDER_UNITS[{b!r}]); give the value with a unit, e.g. \"1 mm\"")
            dim = units.get(k)
            if dim == "count":
                if isinstance(v, bool) or not isinstance(v, int):
                    raise ConfigError(f"scene.{k}: expected an integer (count), got {v!r}")
                dim = None
            kw[k], resolved[k] = self._scene_value(k, v, dim, params[k], f"scene.{k}")
        if "psd" in params and "psd" not in kw and self.psd is not None:
            kw["psd"], resolved["psd"] = self.psd, "psd"
        for name in ("seed", "rng"):
            if name in params and name not in kw:
                kw[name] = resolved[name] = self.seed
                break
        missing = [n for n, p in params.items() if p.default is inspect.Parameter.empty and n not in kw]
        if missing:
            raise ConfigError(f"scene: {fn.__name__}() needs {', '.join('scene.' + m for m in missing)}")
        self._builder_fn, self._builder_kw = fn, kw
        return resolved

    def _scene_value(self, name, v, dim, param, key):
        if isinstance(v, str) and v in self.materials:
            return self.materials[v], v
        if name == "psd" and v == "psd":
            if self.psd is None:
                raise ConfigError(f"{key}: 'psd' refers to the [psd] table, which is missing")
            return self.psd, v
        if isinstance(v, list):
            pairs = [self._scene_value(name, x, dim, param, f"{key}[{i}]") for i, x in enumerate(v)]
            return [p[0] for p in pairs], [p[1] for p in pairs]
        if isinstance(v, bool):
            return v, v
        if dim is not None and dim != "dimensionless":
            x = parse_quantity(v, dim, key)
            return x, x
        if isinstance(v, str):
            m = _QRE.match(v)
            if m and m.group(2) and m.group(2).strip() in _UNIT_TO_DIM:
                x = parse_quantity(v, _UNIT_TO_DIM[m.group(2).strip()], key)
                return x, x
            d = param.default
            if d is not inspect.Parameter.empty and isinstance(d, (int, float)) and not isinstance(d, bool):
                raise ConfigError(f"{key}: expected a number, got {v!r}")
            return v, v
        d = param.default
        if d is not inspect.Parameter.empty and isinstance(d, bool):
            raise ConfigError(f"{key}: expected true or false, got {v!r}")
        return v, v

    # ---------------------------------------------------------------- building
    def scene(self):
        """Build the :class:`~taichidem.Scene` (pair overrides applied). When the builder returns a
        study object (``spreading.SpreadingStudy``), it is kept as ``self.builder_result``."""
        out = self._builder_fn(**self._builder_kw)
        self.builder_result = out
        sc = out if hasattr(out, "add_particles") else (getattr(out, "scene", None) or out[0])
        for p in self.config["pairs"]:
            props = {k: v for k, v in p.items() if k not in ("a", "b")}
            sc.set_pair(p["a"], p["b"], **props)
        return sc

    def _init_runtime(self):
        from ... import runtime
        rt = self.config["runtime"]
        want_arch, want_prec = rt["arch"], rt["precision"]
        if not runtime.is_initialized():
            runtime.init(arch=want_arch, precision=want_prec or "f64", cpu_threads=rt["cpu_threads"])
            return
        if (want_arch and want_arch != runtime.arch_name()) or (want_prec and want_prec != runtime.precision()):
            runtime.init(arch=want_arch or runtime.arch_name(), precision=want_prec or runtime.precision(),
                         cpu_threads=rt["cpu_threads"])

    def build(self, *, outputs: bool = True, resume: bool = False):
        """The Simulation of this study, with the configured outputs attached when ``outputs``."""
        from ... import Simulation
        self._init_runtime()
        s = self.config["simulation"]
        scene = self.scene()
        res = self.builder_result
        if hasattr(res, "build") and hasattr(res, "scene"):
            # a spreading study builds its own Simulation (its defaults for reserve, impact velocity)
            kw = {k: s[k] for k in ("dt", "dt_fraction", "impact_velocity", "skin", "strict", "capacity",
                                    "max_radius", "guards") if s[k] is not None}
            if s["reserve"]:
                kw["reserve"] = s["reserve"]
            sim = res.build(self.model, **kw)
        else:
            sim = Simulation(scene, self.model, dt=s["dt"], dt_fraction=s["dt_fraction"],
                             impact_velocity=s["impact_velocity"], skin=s["skin"], strict=s["strict"],
                             capacity=s["capacity"], reserve=s["reserve"], max_radius=s["max_radius"],
                             guards=s["guards"])
        r = self.config["run"]
        self.steps = r["steps"] if r["steps"] is not None else int(math.ceil(r["duration"] / sim.dt - 1e-9))
        if outputs:
            self.add_outputs(sim, resume=resume)
        return sim

    def resolve_path(self, p) -> str:
        return p if os.path.isabs(p) else os.path.join(self.base_dir, p)

    def add_outputs(self, sim, *, resume: bool = False, out_dir=None) -> list:
        """Attach the configured writer and checkpointer to ``sim`` (``resume``: append to the run file)."""
        from ...io import Checkpointer, WriterHDF5
        from ...triggers import Every
        base = out_dir or None
        rp = (lambda p: os.path.join(base, p) if base and not os.path.isabs(p) else self.resolve_path(p))
        o = self.config["output"]
        if "hdf5" in o:
            h = o["hdf5"]
            trig = Every(steps=h["every_steps"]) if h["every_steps"] else Every(time=h["every_time"])
            obs = {k: OBSERVABLES[k] for k in self.config["metrics"]["observables"]}
            self.writer = WriterHDF5(rp(h["path"]), trigger=trig, precision=h["precision"], contacts=h["contacts"],
                                     compression=h["compression"], observables=obs, initial=h["initial"],
                                     seed=self.seed, config=self.config, mode="a" if resume else "w")
            sim.add_operation(self.writer)
            self.operations.append(self.writer)
        if "checkpoint" in o:
            c = o["checkpoint"]
            d = rp(c["directory"])
            ext = "npz" if c["format"] == "npz" else "h5"
            self.checkpointer = Checkpointer(os.path.join(d, "checkpoint_{step:012d}." + ext),
                                             every=c["every_steps"], keep=c["keep"])
            sim.add_operation(self.checkpointer)
            self.operations.append(self.checkpointer)
        return self.operations

    def close(self, sim=None):
        """Finalize the outputs (last frame, close, XDMF)."""
        for op in self.operations:
            if hasattr(op, "finalize"):
                op.finalize(sim)


def _set(d: dict, dotted: str, value):
    parts = dotted.split(".")
    cur = d
    for p in parts[:-1]:
        if isinstance(cur, list):
            cur = cur[int(p)]
            continue
        nxt = cur.setdefault(p, {})
        if not isinstance(nxt, (dict, list)):
            raise ConfigError(f"--set {dotted}: {p} is not a table")
        cur = nxt
    cur[parts[-1]] = value


def parse_override(text: str):
    """``"key=value"`` -> (key, value), value read as a TOML value (``10``, ``"50 um"``, ``true``) or as a
    bare string if that fails."""
    if "=" not in text:
        raise ConfigError(f"--set {text!r}: expected key=value")
    k, v = text.split("=", 1)
    k, v = k.strip(), v.strip()
    try:
        val = tomllib.loads(f"v = {v}")["v"]
    except tomllib.TOMLDecodeError:
        val = v
    return k, val


def load_config(path_or_dict, overrides: dict | None = None) -> Study:
    """Read and validate a study (a TOML file path or an already parsed dict); ``overrides`` maps
    dotted keys to values (``{"run.steps": 100, "materials.powder.density": "7.8 g/cm3"}``)."""
    if isinstance(path_or_dict, dict):
        raw, path = copy.deepcopy(path_or_dict), None
    else:
        path = os.fspath(path_or_dict)
        with open(path, "rb") as fh:
            try:
                raw = tomllib.load(fh)
            except tomllib.TOMLDecodeError as e:
                raise ConfigError(f"{path}: TOML syntax error: {e}") from None
    for k, v in (overrides or {}).items():
        _set(raw, k, v)
    try:
        return Study(raw, path=path)
    except ConfigError as e:
        if path:
            raise ConfigError(f"{os.path.basename(path)}: {e}") from None
        raise
