"""The spreading study builders: :func:`blade_study` and :func:`roller_study` (scene, recoater, gate,
platform and schedule)."""
from __future__ import annotations

import math

import numpy as np

from ..geometry.motion import MotionStatic
from ..geometry.walls import WallBox, WallCylinder
from ..insertion import fill_box
from ..materials import Material
from ..scene import Scene
from .recoater import RecoaterMotion
from .study import SpreadingStudy, _d_max

__all__ = ["blade_study", "roller_study"]


def _check_pos(name, v, unit="m", allow_zero=False):
    if not (isinstance(v, (int, float)) and math.isfinite(v) and (v > 0 or (allow_zero and v == 0))):
        raise ValueError(f"spreading: {name}={v!r} [{unit}] must be a finite number {'>= 0' if allow_zero else '> 0'}")
    return float(v)


def _common(material, psd, gap, speed, plate_length, width, heap_length, heap_height, layer_thickness, layers,
            wall_material):
    if not isinstance(material, Material):
        raise TypeError(f"spreading: material={material!r} must be a taichidem.Material")
    gap = _check_pos("gap", gap)
    speed = _check_pos("speed", speed, "m/s")
    plate_length = _check_pos("plate_length", plate_length)
    width = _check_pos("width", width)
    heap_length = _check_pos("heap_length", heap_length)
    heap_height = _check_pos("heap_height", heap_height)
    layer_thickness = _check_pos("layer_thickness", layer_thickness)
    if int(layers) != layers or layers < 1:
        raise ValueError(f"spreading: layers={layers!r} must be a positive integer")
    dmin = float(psd.support()[0]) if hasattr(psd, "support") else float(psd.ppf(0.0))
    if gap <= dmin:
        raise ValueError(f"spreading: gap={gap} m is not larger than the smallest particle diameter {dmin} m")
    dmax = _d_max(psd)
    if math.isfinite(dmax) and gap < dmax:
        import warnings
        warnings.warn(f"spreading: gap={gap} m is below the largest particle diameter {dmax} m: such particles "
                      f"can jam between the recoater and the plate (a rigid recoater then squeezes them to "
                      f"overlaps of order R)", stacklevel=3)
    return wall_material or material.replace(name=material.name + "_wall")


def _add_gate(sc, wmat, *, x0, bottom, top, lift):
    """A thin box at x0 ≤ x ≤ x0 + 20 µm holding the heap until the first stroke, moved out of the way
    and back by velocity-free jumps of its motion (``geometry.Motion.add_jump``)."""
    gm = MotionStatic()
    inf = math.inf
    x1 = x0 + 20e-6
    sc.add_wall(WallBox(lo=[x0, -inf, bottom], hi=[x1, inf, top], inside=False), material=wmat, motion=gm,
                name="gate")
    return {"motion": gm, "x0": x0, "x1": x1, "bottom": bottom, "top": top, "open_dz": lift}


def blade_study(*, material: Material, psd, gap: float, blade_speed: float, plate_length: float = 2e-3,
                width: float = 0.3e-3, heap_length: float = 0.6e-3, heap_height: float = 0.4e-3,
                heap_fraction: float = 0.3, blade_thickness: float = 0.2e-3, blade_height: float = 1e-3,
                step_height: float = 0.0, layers: int = 1, layer_thickness: float | None = None,
                wall_material: Material | None = None, periodic: bool = True, substrate=None,
                seed: int = 0, gravity=(0.0, 0.0, -9.81), gate: bool = True,
                overtravel: float | None = None) -> SpreadingStudy:
    """A blade spreading a heap over a build plate (Amrapurkar's thesis, the GranOO IN718 blade-spreading paper, Chakraborty's thesis).

    Lengths in m, speed in m/s. ``gap``: blade edge height above the plate; ``heap_*``: the powder box
    generated ahead of the blade (volume fraction ``heap_fraction`` by random sequential addition, then
    settled by gravity); ``step_height``: the feed plate under the heap is raised by this much (stepped
    bed); ``substrate``: optional (positions, radii) of fixed spheres (rough plate, see
    ``geometry.builders.rough_substrate``); ``layers`` > 1 lowers the platform by ``layer_thickness``
    (default: the gap) and re-doses between passes. ``gate``: a thin wall at x = 0 holds the heap
    while it settles and is taken out when the stroke starts (without it a loose heap slumps over a
    short plate before the blade arrives). The domain ends a little beyond the plate: powder pushed
    off the end leaves it and is removed and counted. ``overtravel`` [m]: how far the blade's front
    goes beyond the end of the plate (default 4 gaps + 0.1 mm; at least the blade thickness, so that
    the blade has left the plate when the layer is measured).
    """
    layer_thickness = gap if layer_thickness is None else layer_thickness
    wmat = _common(material, psd, gap, blade_speed, plate_length, width, heap_length, heap_height,
                   layer_thickness, layers, wall_material)
    blade_thickness = _check_pos("blade_thickness", blade_thickness)
    blade_height = _check_pos("blade_height", blade_height)
    if overtravel is not None:
        overtravel = _check_pos("overtravel", overtravel)
        if overtravel < blade_thickness:
            raise ValueError(f"blade_study: overtravel={overtravel!r} m must be >= blade_thickness="
                             f"{blade_thickness!r} m (the blade must leave the plate)")
    step_height = _check_pos("step_height", step_height, allow_zero=True)
    if step_height >= gap:
        raise ValueError(f"blade_study: step_height={step_height} m must be below gap={gap} m")
    x_start = -heap_length - 0.5 * blade_thickness
    lo = np.array([x_start - blade_thickness - 1e-4, -0.5 * width, -0.5e-3 - layers * layer_thickness])
    hi = np.array([plate_length + 2 * _d_max(psd), 0.5 * width,
                   gap + blade_height + heap_height + (layers) * 0.5e-3])
    sc = Scene(bounds=(lo, hi), periodic=(False, periodic, False), gravity=gravity)
    inf = math.inf
    # build platform (moves down between layers) and feed plate
    platform = RecoaterMotion()
    sc.add_wall(WallBox(lo=[0.0, -inf, -0.3e-3], hi=[plate_length, inf, 0.0], inside=False), material=wmat,
                motion=platform, name="platform")
    sc.add_wall(WallBox(lo=[x_start - blade_thickness - 2e-4, -inf, -0.3e-3], hi=[0.0, inf, step_height],
                        inside=False), material=wmat, name="feed")
    # the blade: body frame has its leading face at x = 0 and its edge at z = gap
    blade_motion = RecoaterMotion()
    sc.add_wall(WallBox(lo=[x_start - blade_thickness, -inf, gap], hi=[x_start, inf, gap + blade_height], inside=False),
                material=wmat, motion=blade_motion, name="blade")
    heap_lo = [x_start + 2e-6, -0.5 * width, step_height]
    heap_hi = [-2e-6, 0.5 * width, step_height + heap_height]
    if substrate is not None:
        sp, sr = substrate
        sc.add_particles(positions=sp, radii=sr, material=wmat, fixed=True)
    avoid = (substrate[0], substrate[1]) if substrate is not None else (None, None)
    x, r = fill_box(heap_lo, heap_hi, psd, volume_fraction=heap_fraction, rng=seed, periodic=(False, periodic, False),
                    avoid_positions=avoid[0], avoid_radii=avoid[1])
    sc.add_particles(positions=x, radii=r, material=material)
    g = None
    if gate:
        g = _add_gate(sc, wmat, x0=0.0, bottom=-1e-4, top=step_height + heap_height + 2 * _d_max(psd),
                      lift=hi[2] - lo[2] + 2 * heap_height + 1e-3)
    st = SpreadingStudy(scene=sc, recoater="blade", motion=blade_motion, platform_motion=platform, material=material,
                          psd=psd, gap=gap, speed=blade_speed, spin=0.0, plate_length=plate_length, width=width,
                          heap_lo=heap_lo, heap_hi=heap_hi, heap_fraction=heap_fraction, recoater_start=x_start,
                          layers=layers, layer_thickness=layer_thickness, seed=seed, lift=2 * gap + heap_height,
                          periodic=periodic, gate=g)
    st.overtravel = overtravel
    return st


def roller_study(*, material: Material, psd, gap: float, roller_speed: float, roller_diameter: float = 3e-3,
                 angular_velocity: float = -2 * math.pi * 100 / 60, plate_length: float = 2e-3, width: float = 0.3e-3,
                 heap_length: float = 0.6e-3, heap_height: float = 0.4e-3, heap_fraction: float = 0.3,
                 layers: int = 1, layer_thickness: float | None = None, wall_material: Material | None = None,
                 periodic: bool = True, seed: int = 0, gravity=(0.0, 0.0, -9.81), gate: bool = True,
                 feed: str = "heap", dose_factor: float = 2.0, piston_speed: float = 0.05) -> SpreadingStudy:
    """A roller translating at ``roller_speed`` [m/s] along +x and spinning at ``angular_velocity``
    [rad/s] about +y (the Al2O3 roller-spreading paper). With the roller moving along +x, ω > 0 is forward rolling (bottom
    surface speed V − ωR); counter-rotation (the Al2O3 roller-spreading paper) is ω < 0 (bottom surface speed V + |ω|R). The
    default −100 rpm is counter-rotating. The roller is an exact analytic cylinder, infinite along y.

    ``feed="heap"``: a heap on a feed plate ahead of the roller (held by a gate until the stroke, as in
    :func:`blade_study`), re-dosed between layers. ``feed="piston"``: the Al2O3 roller-spreading paper's feed box, a pocket
    ``heap_length`` long [m] between the roller's start and the build platform, filled with powder; its
    piston rises before every pass by ``dose_factor`` × layer volume / pocket length (the first rise
    also lifts the settled powder to the plate level) at ``piston_speed`` [m/s]; no powder is inserted
    between layers. The pocket is deep enough for all ``layers``. Limitation: the roller's gap is
    measured from the plate and the feed-box top alike, so only powder raised above ``gap`` is fed; in
    the Al2O3 roller-spreading paper the roller runs at the feed level and the build platform is lowered by the layer
    thickness instead (for thick layers and short feed boxes, ``feed="heap"`` feeds better).
    """
    layer_thickness = gap if layer_thickness is None else layer_thickness
    wmat = _common(material, psd, gap, roller_speed, plate_length, width, heap_length, heap_height,
                   layer_thickness, layers, wall_material)
    Rr = 0.5 * _check_pos("roller_diameter", roller_diameter)
    if feed not in ("heap", "piston"):
        raise ValueError(f"roller_study: feed={feed!r} must be 'heap' or 'piston'")
    dose_factor = _check_pos("dose_factor", dose_factor, "(dimensionless)")
    piston_speed = _check_pos("piston_speed", piston_speed, "m/s")
    dmax = _d_max(psd)
    inf = math.inf
    piston = None
    if feed == "piston":
        # pocket [xf0, xf1] × [-depth, 0]; a 3 d_max ridge between the pocket and the platform
        xf1 = -3 * dmax
        xf0 = xf1 - heap_length
        rises = [dose_factor * (gap if k == 0 else layer_thickness) * plate_length / heap_length
                 for k in range(layers)]
        depth = 2.2 * sum(rises) + 4 * dmax
        x_start = xf0 - 2 * dmax - Rr * 0.0
        floor_lo = -depth - 0.3e-3
    else:
        # the roller parks behind the heap, clear of it (its front a d_max behind the heap's back): parked
        # at -heap_length - 0.6 R it stood inside the heap's back, and settling ejected the powder there
        x_start = -heap_length - Rr - dmax
        floor_lo = -0.3e-3
    lo = np.array([x_start - Rr - 2e-4, -0.5 * width, min(-0.5e-3, floor_lo - 1e-4) - layers * layer_thickness])
    hi = np.array([plate_length + 2 * dmax, 0.5 * width, gap + 2 * Rr + heap_height + layers * 0.5e-3])
    sc = Scene(bounds=(lo, hi), periodic=(False, periodic, False), gravity=gravity)
    platform = RecoaterMotion()
    sc.add_wall(WallBox(lo=[0.0, -inf, -0.3e-3], hi=[plate_length, inf, 0.0], inside=False), material=wmat,
                motion=platform, name="platform")
    if feed == "piston":
        sc.add_wall(WallBox(lo=[lo[0] - 1e-4, -inf, floor_lo], hi=[xf0, inf, 0.0], inside=False), material=wmat,
                    name="feed")
        sc.add_wall(WallBox(lo=[xf1, -inf, floor_lo], hi=[0.0, inf, 0.0], inside=False), material=wmat,
                    name="ridge")
        pm = RecoaterMotion()
        sc.add_wall(WallBox(lo=[xf0, -inf, floor_lo], hi=[xf1, inf, -depth], inside=False), material=wmat,
                    motion=pm, name="piston")
        piston = {"motion": pm, "x0": xf0, "x1": xf1, "rises": rises, "speed": piston_speed, "depth": depth}
        heap_lo = [xf0 + 2e-6, -0.5 * width, -depth]
        heap_hi = [xf1 - 2e-6, 0.5 * width, 0.0]
    else:
        sc.add_wall(WallBox(lo=[lo[0] - 1e-4, -inf, -0.3e-3], hi=[0.0, inf, 0.0], inside=False), material=wmat,
                    name="feed")
        heap_lo = [-heap_length + 2e-6, -0.5 * width, 0.0]
        heap_hi = [-2e-6, 0.5 * width, heap_height]
    center = [x_start, 0.0, gap + Rr]
    rm = RecoaterMotion(center=center, axis=(0, 1, 0))
    sc.add_wall(WallCylinder(center=center, axis=[0, 1, 0], radius=Rr, length=inf), material=wmat, motion=rm,
                name="roller")
    x, r = fill_box(heap_lo, heap_hi, psd, volume_fraction=heap_fraction, rng=seed, periodic=(False, periodic, False))
    sc.add_particles(positions=x, radii=r, material=material)
    g = None
    if gate and feed == "heap":
        g = _add_gate(sc, wmat, x0=0.0, bottom=-1e-4, top=heap_height + 2 * dmax,
                      lift=hi[2] - lo[2] + 2 * heap_height + 1e-3)
    st = SpreadingStudy(scene=sc, recoater="roller", motion=rm, platform_motion=platform, material=material, psd=psd,
                        gap=gap, speed=roller_speed, spin=float(angular_velocity), plate_length=plate_length,
                        width=width, heap_lo=heap_lo, heap_hi=heap_hi, heap_fraction=heap_fraction,
                        recoater_start=x_start, layers=layers, layer_thickness=layer_thickness, seed=seed,
                        lift=2 * gap + heap_height, periodic=periodic, gate=g, piston=piston)
    return st
