"""mkdocs hook: the key tables of the TOML study format, generated from the loader's own schema.

A page containing the marker ``<!-- toml-keys: SECTION -->`` gets a table of that section's keys
(name, kind, unit, default, bounds or choices) read from ``taichidem.app.config.schema``, so the page lists
exactly the keys the loader accepts. ``<!-- toml-builders -->`` lists the scene builders' arguments and
``<!-- toml-terms -->`` the contact terms per model slot with their options. A section the loader no
longer has fails the build (``mkdocs build --strict``) instead of leaving a stale table.
"""
from __future__ import annotations

import inspect
import math
import os
import re
import sys

# the checkout's own package (the one whose docstrings the API pages show), ahead of any installed copy
_ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
if _ROOT not in sys.path:
    sys.path.insert(0, _ROOT)

_MARK = re.compile(r"<!--\s*toml-(keys:\s*([\w.]+)|builders|terms)\s*-->")

_SECTIONS = {"study": "_STUDY", "runtime": "_RUNTIME", "materials.NAME": "_material_spec", "simulation": "_SIM",
             "run": "_RUN", "output.hdf5": "_HDF5", "output.checkpoint": "_CKPT", "output.view": "_VIEW", "metrics": "_METRICS"}


def _fmt(v):
    if isinstance(v, float) and math.isinf(v):
        return "inf" if v > 0 else "-inf"
    if isinstance(v, str):
        return f'`"{v}"`'
    if isinstance(v, bool):
        return f"`{str(v).lower()}`"
    return f"`{v!r}`"


def _keys_table(section: str) -> str:
    from taichidem.app import config as cfg
    from taichidem.app.config import schema
    if section not in _SECTIONS or not hasattr(schema, _SECTIONS[section]):
        raise KeyError(f"toml_keys hook: no schema for section [{section}] in taichidem.app.config.schema")
    spec = getattr(schema, _SECTIONS[section])
    if callable(spec):            # a schema built from declarations (materials: MATERIAL_PROPERTIES)
        spec = spec()
    rows = ["| key | type | unit (bare number) | default | allowed |", "|---|---|---|---|---|"]
    for key, f in spec.items():
        unit = cfg._SI.get(f.dim, "") if f.dim != "dimensionless" else "-"
        if f.dim in ("length", "time"):
            unit += " (unit required)"
        if f.required:
            default = "**required**"
        elif f.default is None:
            default = "none"
        else:
            default = _fmt(f.default)
        allowed = []
        if f.choices:
            allowed.append(", ".join(_fmt(c) for c in f.choices))
        if f.lo is not None:
            allowed.append(f"{'>' if f.lo_open else '≥'} {f.lo}")
        if f.hi is not None:
            allowed.append(f"≤ {f.hi}")
        if getattr(f, "allow_inf", False):
            allowed.append("inf allowed")
        rows.append(f"| `{key}` | {f.kind} | {unit} | {default} | {'; '.join(allowed)} |")
    return "\n".join(rows)


def _builders() -> str:
    from taichidem.app import config as cfg
    out = []
    for name in cfg.BUILDERS:
        fn = cfg._builder(name)
        units = cfg.builder_units(name)          # the declared dimension of every argument
        out.append(f"**`builder = \"{name}\"`**: `{fn.__module__}.{fn.__name__}`\n")
        out.append("| argument | unit | default |\n|---|---|---|")
        for p in inspect.signature(fn).parameters.values():
            dim = units.get(p.name)
            unit = cfg._SI.get(dim, "") if dim and dim != "dimensionless" else "-"
            d = "**required**" if p.default is inspect.Parameter.empty else _fmt(p.default)
            out.append(f"| `{p.name}` | {unit} | {d} |")
        out.append("")
    return "\n".join(out)


def _terms() -> str:
    from taichidem.models.base import SLOTS, registered_terms
    rows = ["| slot | term | options (keyword = default) |", "|---|---|---|"]
    for slot in SLOTS:
        for n, c in registered_terms(slot).items():        # the registry: TOML name -> class
            ps = [p for p in inspect.signature(c.__init__).parameters.values() if p.name != "self"
                  and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)]
            opts = ", ".join(f"`{p.name}` = {'required' if p.default is inspect.Parameter.empty else _fmt(p.default)}"
                             for p in ps) or "none"
            rows.append(f"| `{slot}` | `{n}` | {opts} |")
    return "\n".join(rows)


def on_page_markdown(markdown, page, config, files):
    def sub(m):
        if m.group(2):
            return _keys_table(m.group(2))
        return _builders() if m.group(1) == "builders" else _terms()
    return _MARK.sub(sub, markdown)
