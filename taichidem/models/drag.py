"""One-way gas drag on the particles (a ``Simulation(body_forces=...)`` object), Chakraborty, thesis, §2.2 /
physics-notes §7.

Gidaspow's drag: Ergun for ε_f < 0.8, Wen–Yu above, with ε_f the local gas volume fraction from a
coarse grid. The gas is prescribed (no back-coupling, no pressure-gradient or buoyancy force).
"""

import math

import numpy as np
import taichi as ti

from .. import fmath

__all__ = ["GasDrag", "ARGON_DENSITY", "ARGON_KINEMATIC_VISCOSITY", "gidaspow_beta"]

#: Argon (Chakraborty, thesis, Table 3.4): density [kg/m³] and kinematic viscosity [m²/s].
ARGON_DENSITY = 1.69
ARGON_KINEMATIC_VISCOSITY = 1.24e-5


def gidaspow_beta(eps_f, d, slip, rho_f, mu_f):
    """Interphase momentum-exchange coefficient β [kg/(m³ s)] (python reference of the kernel code).

    ε_f < 0.8 (Ergun):  β = 150 (1-ε_f)² μ / (ε_f d²) + 1.75 (1-ε_f) ρ |u-v| / d
    ε_f ≥ 0.8 (Wen–Yu): β = 3/4 C_d ε_f (1-ε_f) ρ |u-v| / d · ε_f^{-2.65},
                        C_d = 24/Re (1 + 0.15 Re^0.687) (Re < 1000), 0.44 above; Re = ε_f ρ |u-v| d / μ.
    The force on a particle of volume V is F = V β / (1-ε_f) (u - v); as ε_f → 1 and Re → 0 it tends to
    Stokes' 3π μ d (u - v)."""
    es = 1.0 - eps_f
    if eps_f < 0.8:
        return 150.0 * es * es * mu_f / (eps_f * d * d) + 1.75 * es * rho_f * slip / d
    Re = eps_f * rho_f * slip * d / mu_f
    # β/(1-ε_f) written so that Re → 0 stays finite: C_d Re = 24 (1 + 0.15 Re^0.687)
    cdre = 24.0 * (1.0 + 0.15 * Re ** 0.687) if Re < 1000 else 0.44 * Re
    return 0.75 * cdre * mu_f / (d * d) * es * eps_f ** -2.65


@ti.data_oriented
class GasDrag:
    """Gidaspow drag of a prescribed gas flow, for ``td.Simulation(..., body_forces=[GasDrag(...)])``.

    Parameters (keyword-only, SI):

    * ``velocity``: uniform gas velocity u_f, a 3-vector [m/s]; or
    * ``profile``: a ``@ti.func`` taking the particle position (3-vector [m]) and returning u_f [m/s]
      (compiled into the force kernel, e.g. a boundary-layer profile ``u(z)``). Give exactly one.
    * ``gas_density`` ρ_f [kg/m³].
    * ``gas_viscosity``: **dynamic** viscosity μ_f [Pa s]; or ``kinematic_viscosity`` ν_f [m²/s]
      (μ_f = ρ_f ν_f). Give exactly one.
    * ``cell_size`` [m]: edge of the cubic voidage cells (the domain is divided into round(L/cell_size)
      cells per axis, at least one; recommended ≥ 3 particle diameters).
    * ``samples``: 1 (the volume is deposited in the cell of the particle centre) or 27 (default; a
      deterministic version of EDEM's sample-point method: V/27 at each point of the 3×3×3 lattice
      x + R (i, j, k)/2, i, j, k ∈ {-1, 0, 1}, all inside the sphere).
    * ``min_voidage``: lower clamp of ε_f (default 0.3) so overfull cells stay finite.

    The solid fraction per cell is ε_s = Σ V_i / V_cell (periodic axes wrap, particles outside the
    box go to the nearest cell); it is recomputed in a Taichi kernel after every neighbour rebuild
    (``_update``), i.e. whenever some particle has moved half a skin, and on :meth:`update_voidage`.
    The force on particle i is ``F = V_i β / (1 - ε_f) (u_f - v_i)`` (see :func:`gidaspow_beta`), with
    the engine's predicted velocity v_i(t+dt). ``GasDrag.argon(...)`` presets ρ_f = 1.69 kg/m³,
    ν_f = 1.24e-5 m²/s (Chakraborty, thesis). Field ``voidage`` (numpy via :meth:`voidage_grid`) holds ε_f.
    Explicit stability needs dt well below the particle response time ρ_p d² / (18 μ_f).
    """

    def __init__(self, *, velocity=None, profile=None, gas_density: float, gas_viscosity=None,
                 kinematic_viscosity=None, cell_size: float, samples: int = 27, min_voidage: float = 0.3):
        if (velocity is None) == (profile is None):
            raise ValueError("GasDrag: give exactly one of velocity= (3-vector [m/s]) or profile= (@ti.func)")
        if (gas_viscosity is None) == (kinematic_viscosity is None):
            raise ValueError("GasDrag: give exactly one of gas_viscosity= (dynamic, Pa s) or "
                             "kinematic_viscosity= (m^2/s)")
        if not (gas_density > 0 and math.isfinite(gas_density)):
            raise ValueError(f"GasDrag: gas_density={gas_density} [kg/m^3] must be > 0")
        self.gas_density = float(gas_density)
        mu = float(gas_viscosity) if gas_viscosity is not None else float(kinematic_viscosity) * self.gas_density
        if not (mu > 0 and math.isfinite(mu)):
            raise ValueError(f"GasDrag: viscosity must be > 0 (got dynamic {mu} Pa s)")
        self.gas_viscosity = mu
        if not (cell_size > 0 and math.isfinite(cell_size)):
            raise ValueError(f"GasDrag: cell_size={cell_size} [m] must be > 0")
        if samples not in (1, 27):
            raise ValueError(f"GasDrag: samples={samples} must be 1 or 27")
        if not (0 < min_voidage < 1):
            raise ValueError(f"GasDrag: min_voidage={min_voidage} must lie in (0, 1)")
        self.cell_size = float(cell_size)
        self.samples = int(samples)
        self.min_voidage = float(min_voidage)
        self.profile = profile
        self._has_profile = profile is not None
        self.velocity = None if velocity is None else tuple(float(x) for x in velocity)
        if self.velocity is not None and len(self.velocity) != 3:
            raise ValueError(f"GasDrag: velocity={velocity!r} must be a 3-vector [m/s]")
        self._ready = False

    @classmethod
    def argon(cls, **kw):
        """Argon shield gas (Chakraborty, thesis): ρ = 1.69 kg/m³, ν = 1.24e-5 m²/s (μ = 2.0956e-5 Pa s)."""
        return cls(gas_density=ARGON_DENSITY, kinematic_viscosity=ARGON_KINEMATIC_VISCOSITY, **kw)

    # ------------------------------------------------------------------ Simulation hooks
    def _prepare(self, sim):
        sc = sim.scene
        lo = [float(v) for v in sc.lo]
        hi = [float(v) for v in sc.hi]
        self.lo = lo
        self.nc = [max(1, int(round((h - l) / self.cell_size))) for l, h in zip(lo, hi)]
        self.cs = [(h - l) / n for l, h, n in zip(lo, hi, self.nc)]
        self.periodic = tuple(bool(p) for p in sc.periodic)
        self.real = sim.real
        self.solid = ti.field(self.real, tuple(self.nc))
        self.voidage = ti.field(self.real, tuple(self.nc))
        self._vcell = self.cs[0] * self.cs[1] * self.cs[2]
        if self.samples == 27:
            # 3x3x3 lattice of sample points: offsets (-q, 0, q) R per axis, q = 0.5 (all points lie
            # inside the sphere: corner distance sqrt(3)/2 R < R); equal weights.
            self._offs = [(i * 0.5, j * 0.5, k * 0.5) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)]
        else:
            self._offs = [(0.0, 0.0, 0.0)]
        self.voidage.fill(1.0)
        self._ready = True

    def _update(self, sim):
        self._k_voidage(sim.engine)

    def update_voidage(self, sim):
        """Recompute the voidage grid now."""
        self._k_voidage(sim.engine)

    def state_dict(self) -> dict:
        """The voidage grid ε_f (-) as the last neighbour rebuild left it (part of a checkpoint: the grid
        is recomputed at rebuilds, not from the positions at the checkpoint)."""
        return {"voidage": self.voidage.to_numpy()}

    def load_state_dict(self, state: dict) -> None:
        """Put back a grid saved by :meth:`state_dict` (same domain and cell size)."""
        g = np.asarray(state["voidage"])
        if g.shape != tuple(self.nc):
            raise ValueError(f"GasDrag.load_state_dict: voidage grid of shape {g.shape}, expected {tuple(self.nc)} "
                             f"(another domain or cell_size)")
        self.voidage.from_numpy(np.ascontiguousarray(g.astype(self.voidage.to_numpy().dtype)))

    def voidage_grid(self) -> np.ndarray:
        """ε_f per cell, shape (nx, ny, nz)."""
        return self.voidage.to_numpy().astype(float)

    # ------------------------------------------------------------------ kernels
    @ti.func
    def _cell(self, p):
        c = ti.Vector([0, 0, 0])
        for ax in ti.static(range(3)):
            q = ti.cast(ti.floor((p[ax] - self.lo[ax]) / self.cs[ax]), ti.i32)
            if ti.static(self.periodic[ax]):
                q = q % self.nc[ax]
            else:
                q = ti.max(0, ti.min(q, self.nc[ax] - 1))
            c[ax] = q
        return c

    @ti.kernel
    def _k_voidage(self, e: ti.template()):
        ti.loop_config(serialize=e.serialize_light)
        for I in ti.grouped(self.solid):
            self.solid[I] = 0.0
        ti.loop_config(serialize=e.serialize_light)
        for a in range(e.n_particles[None]):
            r = e.r[a]
            vol = 4.0 / 3.0 * ti.math.pi * r * r * r / ti.static(len(self._offs))
            for k in ti.static(range(len(self._offs))):
                off = ti.Vector(ti.static(list(self._offs[k])))
                ti.atomic_add(self.solid[self._cell(e.x[a] + r * off)], vol)
        ti.loop_config(serialize=e.serialize_light)
        for I in ti.grouped(self.solid):
            ef = 1.0 - self.solid[I] / ti.static(self._vcell)
            self.voidage[I] = ti.max(ef, ti.static(self.min_voidage))

    @ti.func
    def force(self, e, a):
        x = e.x[a]
        u = ti.Vector([0.0, 0.0, 0.0])
        if ti.static(self._has_profile):
            u = self.profile(x)
        else:
            u = ti.Vector(ti.static(list(self.velocity)))
        w = u - e.vp[a]
        slip = w.norm()
        r = e.r[a]
        d = 2.0 * r
        ef = self.voidage[self._cell(x)]
        es = 1.0 - ef
        mu = ti.static(self.gas_viscosity)
        rho = ti.static(self.gas_density)
        coef = 0.0                                # β / (1 - ε_f) [kg/(m³ s)]
        if ef < 0.8:
            coef = 150.0 * es * mu / (ef * d * d) + 1.75 * rho * slip / d
        else:
            Re = ef * rho * slip * d / mu
            cdre = 0.44 * Re
            if Re < 1000.0:
                cdre = 24.0 * (1.0 + 0.15 * fmath.pow(Re, 0.687))
            coef = 0.75 * cdre * mu / (d * d) * fmath.pow(ef, -2.65)
        V = 4.0 / 3.0 * ti.math.pi * r * r * r
        return V * coef * w
