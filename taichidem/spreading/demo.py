"""The built-in demo: a blade spreading run that leaves a steady layer (``taichidem demo``)."""
from __future__ import annotations

from .. import metrics as _metrics
from ..materials import Material
from .builders import blade_study
from .study import SpreadingStudy

__all__ = ["demo_study", "run_demo"]


def demo_study(*, smoke: bool = False) -> SpreadingStudy:
    """The built-in default scene, a blade spreading run that leaves a steady layer.

    316L-like steel powder (ρ = 7980 kg/m³, μ = 0.5, rolling friction 0.05, e = 0.5) with Young's
    modulus reduced to 21 MPa (reduced moduli are common practice: 2.1 GPa in Amrapurkar's EDEM thesis; at
    2.1 GPa this scene gave the same layer, and dt grows as E^(-1/2)); truncated-normal PSD 60 ± 8 µm
    (45–80 µm), 855 particles (smoke: 296). The blade moves at 40 mm/s with its edge 300 µm (5 D)
    above a 2 mm plate (smoke: 0.6 mm) in a periodic strip 0.3 mm wide, and stops with its back face
    2 d_max past the plate's end. The heap sits on a feed plate just below the blade edge (the build
    platform lowered by one layer), so the blade pushes all of it towards the plate.

    Why these values: the layer a blade leaves is fed by powder falling into the gap behind the edge,
    so its nominal packing fraction (over the gap) falls with the blade speed and rises with gap/D.
    With this powder φ̄ was 0.06 at 0.2 m/s and 2.5 D, 0.20 at 50 mm/s and 2.5 D, 0.11 at 0.2 m/s and
    4 D, 0.29 at 50 mm/s and 4 D, 0.31 at 50 mm/s and 5 D (``examples/blade_layer_scan.py``)."""
    from ..psd import TruncatedNormal
    steel = Material("316L", density=7980.0, youngs_modulus=2.1e7, poisson_ratio=0.3, restitution=0.5,
                     friction=0.5, rolling_friction=0.05)
    psd = TruncatedNormal(60e-6, 8e-6, 45e-6, 80e-6)
    gap = 300e-6
    kw = dict(material=steel, psd=psd, gap=gap, blade_speed=0.04, width=0.3e-3, step_height=gap - 0.25 * 45e-6,
              overtravel=0.2e-3 + 2 * 80e-6)     # the blade's back face 2 d_max past the plate's end
    if smoke:
        return blade_study(plate_length=0.6e-3, heap_length=0.5e-3, heap_height=0.7e-3, **kw)
    return blade_study(plate_length=2e-3, heap_length=1.2e-3, heap_height=0.9e-3, **kw)


def run_demo(out_dir: str = "taichidem-demo", *, smoke: bool = False, progress=None, echo=print) -> dict:
    """Run the default scene (:func:`demo_study`), write ``run.h5`` (frames, if h5py is installed)
    and ``metrics.json`` into ``out_dir`` (with the metrics' ``"units"``) and return the bed metrics
    (SI units). ``progress`` as in :meth:`SpreadingStudy.run`; ``echo`` (a callable taking one string,
    ``None``: silent) prints the header, the metrics with their units, the files written and the
    commands that view them."""
    progress_ = progress
    progress = echo
    import json
    import os
    os.makedirs(out_dir, exist_ok=True)
    st = demo_study(smoke=smoke)
    from ..models import RollingEPSD, hertz_mindlin
    sim = st.build(hertz_mindlin(rolling=RollingEPSD()))
    writer = None
    h5 = os.path.join(out_dir, "run.h5")
    try:
        from ..io import WriterHDF5
        from ..triggers import Every
        writer = WriterHDF5(h5, trigger=Every(time=2e-3 if not smoke else 1e-3))
        sim.add_operation(writer)
    except ImportError:
        pass
    if progress:
        progress(f"taichidem demo: {sim.n_particles} particles, dt = {sim.dt:.3e} s, writing to {out_dir}/")
    settle = 0.014 if not smoke else 0.008
    res = st.run(settle_time=settle, progress=progress_)
    if writer is not None and hasattr(writer, "close"):
        writer.close()
    m = _metrics.Metrics(res.metrics)
    m.update({"wall_time_s": res.wall_time, "steps": res.steps, "dt_s": float(sim.dt),
              "particle_steps_per_s": res.steps * sim.n_particles / max(res.wall_time, 1e-9)})
    with open(os.path.join(out_dir, "metrics.json"), "w") as fh:
        json.dump({**m, "units": m.units}, fh, indent=2)
    if progress:
        lo, hi = 0.1 * st.plate_length, 0.9 * st.plate_length
        progress(f"bed metrics (layer over x = {lo * 1e3:.2g}-{hi * 1e3:.2g} mm, nominal thickness "
                 f"{st.gap * 1e6:.0f} um = the blade gap):")
        for line in m.lines():
            progress(line)
        _files_written(progress, out_dir, writer)
    return m


def _files_written(echo, out_dir, writer) -> None:
    """The closing lines of the demo: what was written and the commands that show it."""
    import os
    echo(f"wrote {os.path.join(out_dir, 'metrics.json')}"
         + (f" and {writer.path} ({writer.n_frames} frames)" if writer is not None else ""))
    if writer is not None:
        echo(f"  view in the browser:   taichidem view {writer.path}")
        echo(f"  figures and CSV:       taichidem plot {writer.path} --out {os.path.join(out_dir, 'plots')}")
        echo(f"  ParaView / OVITO:      taichidem export {writer.path} --format vtp --out "
             f"{os.path.join(out_dir, 'vtp')}")
