"""Shared helpers of the blade-spreading gallery examples (seed001_blade, seed003_blade_adhesion).

Pure helpers around ``taichidem.spreading.blade_study`` studies: a sampler that measures under and
ahead of the moving blade during the stroke (mass flow rate, heap repose angle, overlaps), per-cell bed
metrics along the plate, trend bookkeeping, JSON output and figures (matplotlib if installed, else a
minimal numpy PNG writer). SI units inside; every function states its units.
"""
from __future__ import annotations

import json
import math
import struct
import zlib

import numpy as np

from taichidem import metrics

__all__ = ["fast_wall_motions", "run_study", "StrokeSampler", "blade_front", "cell_metrics", "layer_box_packing", "finite_metrics", "trend",
           "write_json", "line_figure", "accounting"]


def fast_wall_motions(scene) -> int:
    """Kept for the examples that call it; wraps nothing now and returns 0. It used to replace the
    per-step pure-Python poses; ``Simulation`` now evaluates every taichidem ``Motion`` vectorised over
    a block of steps (``Motion.poses``), and a wrapped motion is not a ``RecoaterMotion``, so a study's
    schedule state (what a checkpoint saves) would lose its strokes."""
    return 0


class _WallClock:
    """Operation that never fires and carries the wall time [s] spent before the last restore in its
    state, so a run resumed from a checkpoint reports its whole cost."""

    def __init__(self):
        from taichidem.spreading.study import _Never
        self.trigger = _Never()
        self.before = 0.0
        self.t0 = None

    def __call__(self, sim):
        pass

    def elapsed(self) -> float:
        import time
        return self.before + (time.perf_counter() - self.t0 if self.t0 is not None else 0.0)

    def state_dict(self) -> dict:
        return {"elapsed": self.elapsed()}

    def load_state_dict(self, state: dict) -> None:
        import time
        self.before = float(state["elapsed"])
        self.t0 = time.perf_counter()


#: steps between the checkpoints of run_study in the example scripts (their --checkpoint-every)
CHECKPOINT_EVERY = 20000
#: ``--sleep``: put the powder at rest behind the blade to sleep (``SpreadingStudy.attach_sleep``; None: off)
SLEEP = None
#: progress lines of run_study (``taichidem.progress.Progress`` keywords, e.g. ``{"interval": 600.0,
#: "percent": 5.0}``: a timestamped line on stderr every 10 minutes or 5 % of the schedule, whichever
#: comes first); None: none (the scripts set it at seed scale, where one run takes hours)
PROGRESS = None


def point_tag(p: dict, seed: int) -> str:
    """A file-name tag of a sweep point and its random seed (for checkpoint directories)."""
    keys = [k for k in sorted(p) if k != "group"]
    return "_".join(f"{k}{p[k]:g}" if isinstance(p[k], (int, float)) else f"{k}{p[k]}" for k in keys) + f"_s{seed}"


def run_study(study, *, settle_time: float, checkpoint: str | None = None, checkpoint_every: int = 20000):
    """``study.run(settle_time=...)`` -> (layer metrics dict, steps).

    ``checkpoint``: a directory; a checkpoint of the Simulation (with the study's schedule and the
    state of every operation that has one, e.g. :class:`StrokeSampler`) is written there every
    ``checkpoint_every`` steps (the last one kept), and when the directory already holds one the
    run is first restored from it, so a run killed and started again with the same arguments
    continues where its last checkpoint stood. The operations must be added in the same order as in
    the run that wrote it (call this after adding them). ``study.resume_info`` then says whether it
    resumed (``resumed_from_step``) and the wall time [s] of the whole run over all restarts
    (``wall_time_s``, filled in at the end).

    Workaround: taichidem's ``SpreadingStudy.layer_metrics`` (via ``bed_metrics``) raised on
    ``r.max()`` of an empty array when every particle had left the domain (the whole heap pushed off
    the plate); then the layer metrics are returned empty (``{"layer_empty": True}``) and the caller
    computes its own from the snapshot."""
    import time
    sim = study.sim
    info = {"resumed_from_step": None, "checkpoint_dir": checkpoint, "sleep": bool(SLEEP)}
    if SLEEP and study.sleep is None:
        # before the checkpointer: a resumed run adds its operations in the same order
        study.attach_sleep(SLEEP)
    clock = None
    if checkpoint is not None:
        import os
        from taichidem.io.checkpoint import Checkpointer
        os.makedirs(checkpoint, exist_ok=True)
        clock = _WallClock()
        sim.add_operation(clock)
        latest = Checkpointer.find_latest(checkpoint)
        sim.add_operation(Checkpointer(checkpoint, every=checkpoint_every, keep=1))
        if latest is not None:
            sim.restore(latest)
            info["resumed_from_step"] = int(sim.step)
            print(f"  resumed from {latest} at step {sim.step} (t = {sim.time:.6g} s)", flush=True)
        else:
            clock.t0 = time.perf_counter()
    study.resume_info = info
    progress = None
    if PROGRESS:
        from taichidem.progress import Progress
        progress = Progress(1.0, mode="plain", desc="stroke", **PROGRESS)   # run sets total and start
    try:
        res = study.run(settle_time=settle_time, progress=progress)
        out = dict(res.metrics), int(res.steps)
    except ValueError as e:
        snap = study.sim.snapshot()
        if "zero-size array" in str(e) and not (~snap["fixed"]).any():
            out = {"layer_empty": True}, int(study.sim.step)
        else:
            raise
    if clock is not None:
        info["wall_time_s"] = clock.elapsed()
    if study.sleep is not None and study.sleep.history:
        info["sleep"] = sleep_summary(study.sleep)
    return out


def sleep_summary(sleep) -> dict:
    """What a :class:`taichidem.Sleep` operation did: its checks, the share of particle-checks asleep
    and the most particles asleep at once (from its history: step, awake, asleep, slept, woken)."""
    h = np.asarray(sleep.history, float).reshape(-1, 5)
    return {"checks": int(sleep.n_checks), "asleep_max": int(h[:, 2].max()) if len(h) else 0,
            "asleep_share": float(h[:, 2].sum() / max(1.0, (h[:, 1] + h[:, 2]).sum()))}


def blade_front(study, sim) -> float:
    """x [m] of the blade's front (leading) face now: body frame front at ``recoater_start`` plus the
    translation of the blade's pose."""
    return float(study.recoater_start + sim.wall_pose("blade")["t"][0])


def _relative_overlaps(snap) -> np.ndarray:
    if len(snap.get("contact_overlap", [])) == 0:
        return np.zeros(0)
    p = snap["contact_pairs"]
    r = snap["radius"]
    rc = np.minimum(r[p[:, 0]], r[p[:, 1]])
    return snap["contact_overlap"] / rc


class StrokeSampler:
    """Operation ``op(sim)`` (attach with ``sim.add_operation(op, Every(time=...))``) that samples while
    the blade moves forward with its front inside ``[x_lo, x_hi]`` [m]:

    * mass flow rate [kg/s] through the sensor box under the blade (x between its back and front
      faces, z from ``floor`` [m] to the blade edge ``gap``, the whole periodic width), Amrapurkar's thesis eq 5.2,
      with absolute velocities (EDEM's sensor, ``mfr_abs``) and relative to the blade (``mfr_rel``,
      sign flipped so that powder left behind counts positive);
    * repose angle [deg] of the heap ahead of the blade (``metrics.recoater_heap_repose_angle`` on the
      surface profile of the powder ahead of the front, toe height ``toe_height`` [m]) if ``repose``;
    * relative overlaps δ/min(R_i, R_j) [-] of all contacts (max and 99th percentile) if ``overlaps``.
    Fixed particles (a rough substrate) are ignored for the flow and the heap profile.
    """

    def __init__(self, study, *, x_lo, x_hi, floor=0.0, toe_height=0.0, repose=True, overlaps=True,
                 profile_dx=None):
        self.study = study
        self.x_lo, self.x_hi = float(x_lo), float(x_hi)
        self.floor = float(floor)
        self.toe_height = float(toe_height)
        self.repose, self.overlaps = bool(repose), bool(overlaps)
        self.profile_dx = profile_dx
        self.thickness = None
        self.samples = []
        self.max_overlap = 0.0          # over all samples, also outside the window [-]
        self.p99_overlap = 0.0

    def _thickness(self, sim):
        if self.thickness is None:
            w = sim.scene.walls[[wl.name for wl in sim.scene.walls].index("blade")].wall
            self.thickness = float(np.asarray(w.hi)[0] - np.asarray(w.lo)[0])
        return self.thickness

    def __call__(self, sim):
        st = self.study
        pose = sim.wall_pose("blade")
        vx = float(pose["v"][0])
        if self.overlaps:
            snap = sim.snapshot(contacts=True)
            rel = _relative_overlaps(snap)
            if rel.size:
                self.max_overlap = max(self.max_overlap, float(rel.max()))
                self.p99_overlap = max(self.p99_overlap, float(np.percentile(rel, 99)))
        if vx <= 0:
            return
        front = blade_front(st, sim)
        if not (self.x_lo <= front <= self.x_hi):
            return
        if not self.overlaps:
            snap = sim.snapshot()
        free = ~snap["fixed"]
        if not free.any():
            return
        x, v, m, r = snap["position"][free], snap["velocity"][free], snap["mass"][free], snap["radius"][free]
        W = st.width
        per = W if st.periodic else None
        lo = [front - self._thickness(sim), -0.5 * W, self.floor]
        hi = [front, 0.5 * W, st.gap]
        s = {"time": float(sim.time), "front": front}
        s["mfr_abs"] = metrics.mass_flow_rate(x, v, m, lo=lo, hi=hi, periodic_y=per)
        s["mfr_rel"] = -metrics.mass_flow_rate(x, v, m, lo=lo, hi=hi, sensor_velocity=[vx, 0.0, 0.0], periodic_y=per)
        if self.repose:
            dx = self.profile_dx or 2.0 * float(np.median(r))
            x1 = min(front + 3e-3, st.plate_length + 2 * float(r.max()))
            if x1 - front > 4 * dx:
                edges = np.arange(front, x1 + 0.5 * dx, dx)
                sel = (x[:, 0] > front - 2 * r.max()) & (x[:, 0] < x1 + 2 * r.max())
                if sel.sum() >= 3:
                    H = metrics.surface_profile(x[sel], r[sel], x_edges=edges,
                                                y_edges=np.linspace(-0.5 * W, 0.5 * W, 5), floor=self.floor,
                                                periodic_y=per)
                    xc = 0.5 * (edges[1:] + edges[:-1])
                    s["repose_deg"] = metrics.recoater_heap_repose_angle(xc, H, x_front=front,
                                                                         layer_height=self.toe_height)
        self.samples.append(s)

    def state_dict(self) -> dict:
        """The samples so far and the overlap maxima (saved in checkpoints)."""
        return {"samples": [dict(s) for s in self.samples], "max_overlap": self.max_overlap,
                "p99_overlap": self.p99_overlap}

    def load_state_dict(self, state: dict) -> None:
        self.samples = [{k: float(v) for k, v in s.items()} for s in state["samples"]]
        self.max_overlap, self.p99_overlap = float(state["max_overlap"]), float(state["p99_overlap"])

    def summary(self) -> dict:
        """Means over the window samples: ``mfr_abs``, ``mfr_rel`` [kg/s], ``repose_deg`` [deg] (NaN-aware),
        ``n_samples``, plus ``max_overlap_rel`` and ``p99_overlap_rel`` [-]."""
        out = {"n_samples": len(self.samples)}
        for k in ("mfr_abs", "mfr_rel", "repose_deg"):
            vals = np.array([s[k] for s in self.samples if k in s and np.isfinite(s[k])], float)
            out[k] = float(vals.mean()) if vals.size else float("nan")
            if k == "repose_deg":
                out["repose_samples"] = int(vals.size)
        if self.overlaps:
            out["max_overlap_rel"] = self.max_overlap
            out["p99_overlap_rel"] = self.p99_overlap
        return out


def layer_box_packing(snap, *, x_range, width, z_range, periodic=True) -> dict:
    """Packing of the layer in one box bin (Amrapurkar's thesis eq 5.3) [-]: free-particle solid volume over the box
    volume (``phi_box``) and over the box volume left free by fixed substrate spheres (``phi_avail``)."""
    x, r, fx = snap["position"], snap["radius"], snap["fixed"]
    per = width if periodic else None
    lo = [x_range[0], -0.5 * width, z_range[0]]
    hi = [x_range[1], 0.5 * width, z_range[1]]
    vbox = (hi[0] - lo[0]) * width * (hi[2] - lo[2])
    g = lambda sel: (metrics.packing_fraction_box(x[sel], r[sel], lo=lo, hi=hi, periodic_y=per) * vbox  # noqa: E731
                     if sel.any() else 0.0)
    vs_free = g(~fx)
    vs_fix = g(fx)
    return {"phi_box": vs_free / vbox, "phi_avail": vs_free / max(vbox - vs_fix, 1e-300),
            "substrate_fraction": vs_fix / vbox}


def cell_metrics(snap, *, x_edges, width, z_range, periodic=True) -> dict:
    """Metrics of §2.4 of the GranOO IN718 blade-spreading paper by cell along the plate (cells ``x_edges`` [m] × full width × ``z_range`` [m]):
    ``phi`` packing fraction of the free powder in the volume not taken by fixed substrate spheres [-],
    ``phi_raw`` over the whole cell volume [-], ``Z`` mean coordination number of the free particles whose
    centre lies in the cell (touching particle–particle contacts, substrate spheres included, plate-wall
    contacts not) [-], ``d_mean`` number-mean diameter [m], ``count`` particles per cell."""
    x, r, fx = snap["position"], snap["radius"], snap["fixed"]
    per = width if periodic else None
    ye = np.array([-0.5 * width, 0.5 * width])
    ze = np.asarray(z_range, float)
    xe = np.asarray(x_edges, float)
    cellv = np.diff(xe) * width * (ze[1] - ze[0])

    def solid(sel):
        if not sel.any():
            return np.zeros(len(xe) - 1)
        g = metrics.packing_fraction_grid(x[sel], r[sel], x_edges=xe, y_edges=ye, z_edges=ze, periodic_y=per)
        return g.solid_volume[:, 0, 0]

    vf, vx = solid(~fx), solid(fx)
    inzone = (~fx) & (x[:, 2] >= ze[0]) & (x[:, 2] < ze[1])
    pairs = snap["contact_pairs"][snap["contact_touching"]] if "contact_pairs" in snap else np.zeros((0, 2), int)
    Z = metrics.coordination_by_cell(x, pairs, edges=xe, mask=inzone)
    dm = metrics.mean_diameter_by_cell(x, r, edges=xe, mask=inzone)
    cnt = np.histogram(x[inzone, 0], bins=xe)[0]
    return {"x_center": 0.5 * (xe[1:] + xe[:-1]), "phi": vf / np.maximum(cellv - vx, 1e-300), "phi_raw": vf / cellv,
            "Z": Z, "d_mean": dm, "count": cnt}


def accounting(study, sim) -> dict:
    """Particle accounting of a finished pass (free particles only): inserted, on the plate, in the
    heap region (x < 0), elsewhere in the domain (falling beyond the plate), removed; ``balanced`` is
    inserted == on plate + heap + elsewhere + removed."""
    snap = sim.snapshot()
    free = ~snap["fixed"]
    x = snap["position"][free, 0]
    n_fixed = int((~free).sum())
    inserted = int(study.n_inserted) - n_fixed
    on_plate = int(((x >= 0) & (x <= study.plate_length)).sum())
    heap = int((x < 0).sum())
    other = int(free.sum()) - on_plate - heap
    removed = int(sim.n_removed)
    return {"inserted": inserted, "on_plate": on_plate, "in_heap": heap, "elsewhere": other, "removed": removed,
            "fixed": n_fixed, "balanced": inserted == on_plate + heap + other + removed}


def finite_metrics(d: dict) -> tuple[dict, list]:
    """Split a flat dict into its finite numbers and the names of the non-finite (unmeasured) ones."""
    good, bad = {}, []
    for k, v in d.items():
        if isinstance(v, (bool, np.bool_)):
            good[k] = bool(v)
        elif isinstance(v, (int, np.integer)):
            good[k] = int(v)
        elif isinstance(v, (float, np.floating)):
            if math.isfinite(float(v)):
                good[k] = float(v)
            else:
                bad.append(k)
    return good, bad


def trend(name: str, ok, detail: str) -> dict:
    """A trend check: ``status`` PASS / FAIL / SKIP (``ok`` None: not enough points), with the numbers."""
    status = "SKIP" if ok is None else ("PASS" if ok else "FAIL")
    print(f"{status}: {name} -- {detail}", flush=True)
    return {"trend": name, "status": status, "detail": detail}


def _clean(o):
    if isinstance(o, dict):
        return {str(k): _clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_clean(v) for v in o]
    if isinstance(o, np.ndarray):
        return _clean(o.tolist())
    if isinstance(o, (np.bool_, bool)):
        return bool(o)
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (float, np.floating)):
        return float(o) if math.isfinite(float(o)) else None
    return o


def write_json(path: str, obj) -> None:
    """Strict JSON (NaN and inf written as null)."""
    with open(path, "w") as fh:
        json.dump(_clean(obj), fh, indent=1, allow_nan=False)


# ------------------------------------------------------------------------------------------- figures
def _have_mpl():
    try:
        import matplotlib
        matplotlib.use("Agg", force=True)
        import matplotlib.pyplot  # noqa: F401
        return True
    except Exception:
        return False


def _png(path, img):
    """Write an (h, w, 3) uint8 image as PNG (zlib, no dependencies)."""
    h, w, _ = img.shape
    raw = b"".join(b"\x00" + img[y].tobytes() for y in range(h))

    def chunk(t, d):
        c = struct.pack(">I", len(d)) + t + d
        return c + struct.pack(">I", zlib.crc32(t + d) & 0xFFFFFFFF)
    with open(path, "wb") as fh:
        fh.write(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
                 + chunk(b"IDAT", zlib.compress(raw, 9)) + chunk(b"IEND", b""))


def _fallback_panels(path, panels):
    """Bare line plots (no text) when matplotlib is missing: one panel per entry, series in colours."""
    cols = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189)]
    W, H, pad = 320, 240, 20
    img = np.full((H, W * len(panels), 3), 255, np.uint8)
    for p, pan in enumerate(panels):
        xs = np.concatenate([np.asarray(s[1], float) for s in pan["series"]] or [np.zeros(1)])
        ys = np.concatenate([np.asarray(s[2], float) for s in pan["series"]] or [np.zeros(1)])
        ok = np.isfinite(xs) & np.isfinite(ys)
        if not ok.any():
            continue
        x0, x1, y0, y1 = xs[ok].min(), xs[ok].max(), ys[ok].min(), ys[ok].max()
        x1, y1 = (x1 if x1 > x0 else x0 + 1), (y1 if y1 > y0 else y0 + 1)
        img[H - pad, p * W + pad: (p + 1) * W - pad] = 0
        img[pad:H - pad, p * W + pad] = 0
        for k, (_, sx, sy) in enumerate(pan["series"]):
            sx, sy = np.asarray(sx, float), np.asarray(sy, float)
            px = (p * W + pad + (sx - x0) / (x1 - x0) * (W - 2 * pad)).astype(int)
            py = (H - pad - (sy - y0) / (y1 - y0) * (H - 2 * pad)).astype(int)
            for a in range(len(px)):
                if not (np.isfinite(sx[a]) and np.isfinite(sy[a])):
                    continue
                img[max(py[a] - 2, 0):py[a] + 3, max(px[a] - 2, 0):px[a] + 3] = cols[k % len(cols)]
                if a + 1 < len(px) and np.isfinite(sy[a + 1]):
                    n = max(abs(px[a + 1] - px[a]), abs(py[a + 1] - py[a]), 1)
                    for t in np.linspace(0, 1, n + 1):
                        img[int(py[a] + t * (py[a + 1] - py[a])), int(px[a] + t * (px[a + 1] - px[a]))] = cols[k % len(cols)]
    _png(path, img)


def line_figure(path: str, panels: list, *, title: str = "") -> str:
    """Figure with one panel per dict ``{"xlabel", "ylabel", "series": [(label, x, y), ...]}``; PNG at
    ``path``. Uses matplotlib if installed, else a bare numpy PNG (no labels)."""
    if _have_mpl():
        import matplotlib.pyplot as plt
        fig, axes = plt.subplots(1, len(panels), figsize=(3.6 * len(panels), 3.0), dpi=90, squeeze=False)
        for ax, pan in zip(axes[0], panels):
            for lab, x, y in pan["series"]:
                ax.plot(x, y, "o-", label=lab, ms=4)
            ax.set_xlabel(pan.get("xlabel", ""))
            ax.set_ylabel(pan.get("ylabel", ""))
            if pan.get("title"):
                ax.set_title(pan["title"], fontsize=9)
            if len(pan["series"]) > 1:
                ax.legend(fontsize=7)
            ax.grid(alpha=0.3)
        if title:
            fig.suptitle(title, fontsize=10)
        fig.tight_layout()
        fig.savefig(path)
        plt.close(fig)
    else:
        _fallback_panels(path, panels)
    return path


def markdown_table(points: list, columns: list) -> str:
    """Markdown table of sweep points: ``columns`` = [(header, function(point) -> str)]."""
    head = "| " + " | ".join(h for h, _ in columns) + " |"
    sep = "|" + "|".join("---" for _ in columns) + "|"
    rows = []
    for p in points:
        cells = []
        for _, f in columns:
            try:
                cells.append(f(p))
            except (KeyError, TypeError, ValueError):
                cells.append("–")
        rows.append("| " + " | ".join(cells) + " |")
    return "\n".join([head, sep] + rows) + "\n"


def trends_markdown(trends: list) -> str:
    return "\n".join(f"- **{t['status']}** {t['trend']}: {t['detail']}" for t in trends) + "\n"
