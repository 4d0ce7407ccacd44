"""The time step: the Rayleigh time and the Hertz contact time of the scene's particles, and the
choice of ``dt`` (``dt="auto"`` or an explicit step checked by the dt guard) of a
:class:`~taichidem.Simulation` (:class:`TimeStepChoice`, mixed into it).
"""
from __future__ import annotations

import math

import numpy as np

from . import guards as _guards

__all__ = ["TimeStepChoice", "rayleigh_time", "hertz_contact_time"]


def rayleigh_time(radius: float, density: float, shear_modulus: float, poisson_ratio: float) -> float:
    """Rayleigh time T_R = π R sqrt(ρ/G) / (0.1631 ν + 0.8766) [s]."""
    return math.pi * radius * math.sqrt(density / shear_modulus) / (0.1631 * poisson_ratio + 0.8766)


def hertz_contact_time(m_eff: float, r_eff: float, e_eff: float, v: float) -> float:
    """Elastic Hertz contact duration t_c = 2.87 (m*² / (R* E*² v))^(1/5) [s]."""
    return 2.87 * (m_eff ** 2 / (r_eff * e_eff ** 2 * v)) ** 0.2


class TimeStepChoice:
    """Mixin of :class:`~taichidem.Simulation`: the choice of its time step (``_choose_dt``)."""

    def _choose_dt(self, dt, P, impact_velocity, strict):
        sc = self.scene
        mats = sc.materials
        n = len(P["radius"])
        v_imp = impact_velocity
        if v_imp is None:
            v0 = float(np.linalg.norm(P["velocity"], axis=1).max()) if n else 0.0
            H = float(sc.hi[2] - sc.lo[2]) if sc.gravity[2] != 0 else 0.0
            vg = math.sqrt(2 * float(np.linalg.norm(sc.gravity)) * H)
            vw = 0.0
            for w in sc.walls:
                if w.motion is not None and hasattr(w.motion, "pose"):
                    try:
                        for t in np.linspace(0, 1.0, 11):
                            vw = max(vw, float(np.linalg.norm(w.motion.pose(t).v)))
                    except Exception:
                        pass
            v_imp = max(v0, vg, vw, 0.1)
        t_r, t_c = math.inf, math.inf
        # the normal term declares its contact-time law (models.NormalHertz.contact_time_law); terms
        # without one (JKR, DMT) are Hertzian
        is_hooke = getattr(self.model.normal, "contact_time_law", "hertz") == "linear"
        # fixed particles (a rough substrate) never move: their own Rayleigh time does not limit dt
        mob = np.asarray(P.get("fixed", np.zeros(n)), bool) == 0 if n else np.zeros(0, bool)
        if n and not mob.any():
            mob = np.ones(n, bool)
        used = set(P["material"][mob].tolist()) if n else set(range(len(mats)))
        for mi in used:
            m = mats[mi]
            rmin = float(P["radius"][mob & (P["material"] == mi)].min()) if n else self.r_min
            mass = 4.0 / 3.0 * math.pi * rmin ** 3 * m.density
            if is_hooke:
                k = self._pairs[mi][mi]["stiffness"]
                t_c = min(t_c, math.pi * math.sqrt(0.5 * mass / k))
            else:
                if math.isfinite(m.youngs_modulus):
                    t_r = min(t_r, rayleigh_time(rmin, m.density, m.shear_modulus, m.poisson_ratio))
                E = self._pairs[mi][mi]["effective_modulus"]
                t_c = min(t_c, hertz_contact_time(0.5 * mass, 0.5 * rmin, E, v_imp))
        crit = min(t_r, t_c / 10.0)
        info = {"rayleigh_time": t_r, "contact_time": t_c, "impact_velocity": v_imp, "critical_dt": crit}
        if isinstance(dt, str):
            if dt != "auto":
                raise ValueError(f"Simulation: dt={dt!r} must be a number [s] or 'auto'")
            if not (0 < self.dt_fraction <= 1.0):
                raise ValueError(f"Simulation: dt_fraction={self.dt_fraction} must lie in (0, 1]")
            value = min(self.dt_fraction * t_r, t_c / 10.0)
            info["mode"] = "auto"
        else:
            value = float(dt)
            if not (value > 0 and math.isfinite(value)):
                raise ValueError(f"Simulation: dt={dt} [s] must be finite and > 0")
            info["mode"] = "explicit"
            mode = "error" if strict else self.guard_settings["dt"]      # the dt guard (taichidem.guards)
            _guards.dt_guard(value, info, mode)
        return value, info
