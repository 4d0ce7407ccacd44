"""What a spreading run measures: the bed metrics of a layer and the result of a run."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import metrics as _metrics

__all__ = ["SpreadingResult", "bed_metrics"]


@dataclass
class SpreadingResult:
    """What a spreading run produced: ``metrics`` (dict of floats, SI; ``metrics.units`` names the unit
    of each key, see ``taichidem.metrics.METRIC_UNITS``), ``layers`` (per-layer metrics), ``snapshot``
    (final state), wall time [s], steps."""
    metrics: dict
    layers: list
    snapshot: dict
    wall_time: float
    steps: int

    @property
    def units(self) -> dict:
        """``{key: unit}`` of the layer metrics."""
        return _metrics.units_of(list(self.layers) or [self.metrics])

    def table(self):
        """The layers' metrics as a table, one row per layer (index ``layer``, from 0): a pandas
        DataFrame when pandas is installed (``.attrs["units"]``), else a list of records."""
        return _metrics.as_table([{"layer": k, **m} for k, m in enumerate(self.layers)], index="layer")


def bed_metrics(snap: dict, *, x_range, width: float, layer_top: float, floor: float = 0.0, cells_x: int = 20,
                cells_y: int = 1, periodic_y: float | None = None, substrate_top: float | None = None) -> dict:
    """Bed quality of the layer between ``floor`` and ``layer_top`` [m] over ``x_range`` [m]: grid
    packing fraction (mean φ̄ ``phi_mean`` and std S ``phi_std``, N−1, as in the roller-spreading study
    of Al2O3 powder-bed density, eqs 12-14: solid
    volume over the nominal layer ``floor``-``layer_top``, the gap for a spreading pass), the layer's
    packing density, surface roughness R_q and R_ku of the top profile, coverage, coordination number
    (if contacts are in ``snap``), and the layer as deposited: ``layer_height`` [m], the mean surface
    height above ``floor``, and ``phi_below_surface`` [-], the solid fraction between ``floor`` and
    that mean surface (a layer that fills only part of the gap has φ̄ ≈ phi_below_surface ×
    layer_height / (layer_top − floor)); and ``phi_core`` [-], the solid fraction of the layer's interior,
    from one number-mean diameter above its base to one below the mean surface
    (``metrics.core_packing_fraction``; NaN when the layer is less than two diameters high). The base
    is ``substrate_top`` [m], the tops of the fixed spheres of a rough plate (left out of ``snap``), or
    ``floor`` when it is not given."""
    x, r = snap["position"], snap["radius"]
    y0 = -0.5 * width
    if len(r) == 0:                      # everything left the domain: an empty bed, said as such
        out = {k: 0.0 for k in ("phi_mean", "phi_std", "packing_density", "surface_mean", "Rq", "Rku",
                                "coverage", "layer_height", "phi_below_surface")}
        out["Rku"] = float("nan")
        out["phi_core"] = float("nan")
        if "contact_pairs" in snap:
            out["coordination"] = float("nan")
        return out
    xe = np.linspace(x_range[0], x_range[1], cells_x + 1)
    ye = np.linspace(y0, y0 + width, cells_y + 1)
    ze = np.array([floor, layer_top])
    g = _metrics.packing_fraction_grid(x, r, x_edges=xe, y_edges=ye, z_edges=ze, periodic_y=periodic_y)
    out = {"phi_mean": float(g.mean), "phi_std": float(g.std)}
    out["packing_density"] = float(_metrics.packing_fraction_box(x, r, lo=[x_range[0], y0, floor],
                                                                 hi=[x_range[1], y0 + width, layer_top],
                                                                 periodic_y=periodic_y))
    hx = np.linspace(x_range[0], x_range[1], max(8, 4 * cells_x) + 1)
    sel = (x[:, 2] - r) < layer_top + 2 * r.max()
    H = _metrics.surface_profile(x[sel], r[sel], x_edges=hx, y_edges=ye[[0, -1]], floor=floor, periodic_y=periodic_y)
    rough = _metrics.roughness(H)
    out.update({"surface_mean": float(rough.mean), "Rq": float(rough.rq), "Rku": float(rough.rku)})
    out["layer_height"] = max(float(rough.mean) - floor, 0.0)
    out["phi_below_surface"] = (float(_metrics.packing_fraction_box(
        x, r, lo=[x_range[0], y0, floor], hi=[x_range[1], y0 + width, float(rough.mean)], periodic_y=periodic_y))
        if out["layer_height"] > 0 else 0.0)
    base = floor if substrate_top is None else max(float(substrate_top), floor)
    out["phi_core"] = float(_metrics.core_packing_fraction(
        x, r, x_range=x_range, y_range=(y0, y0 + width), base=base, surface=float(rough.mean),
        periodic_y=periodic_y))
    hm = _metrics.surface_height_map(x[sel], r[sel], x_edges=hx, y_edges=np.linspace(y0, y0 + width, 5),
                                     floor=floor, periodic_y=periodic_y)
    out["coverage"] = float(_metrics.coverage(hm, threshold=floor + 0.5 * float(np.median(r))))
    if "contact_pairs" in snap:
        inlayer = (x[:, 0] >= x_range[0]) & (x[:, 0] <= x_range[1]) & (x[:, 2] < layer_top)
        z = _metrics.coordination_numbers(snap["contact_pairs"][snap["contact_touching"]], len(r))
        out["coordination"] = float(z[inlayer].mean()) if inlayer.any() else float("nan")
    return out


def _free_only(snap: dict) -> dict:
    """The snapshot restricted to the mobile particles (contacts with fixed ones dropped)."""
    keep = ~np.asarray(snap["fixed"], bool)
    out = {k: (v[keep] if isinstance(v, np.ndarray) and v.shape[:1] == keep.shape else v)
           for k, v in snap.items() if not k.startswith("contact_")}
    if "contact_pairs" in snap:
        new = np.full(len(keep), -1)
        new[keep] = np.arange(int(keep.sum()))
        p = snap["contact_pairs"]
        ok = keep[p[:, 0]] & keep[p[:, 1]] if len(p) else np.zeros(0, bool)
        for k, v in snap.items():
            if k.startswith("contact_"):
                out[k] = v[ok]
        out["contact_pairs"] = new[p[ok]] if len(p) else p
    return out
