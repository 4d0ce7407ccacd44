"""Pure-python helpers for liquid bridges (Chakraborty, thesis): Mikami et al. (1998) fits, Shi & McCarthy bridge
volume, relative humidity → moisture content (Ma et al.; Chakraborty, thesis, eq 2.36).

Conventions (SI): radii [m], volumes [m³], surface tension γ_l [N/m], contact angle θ [rad], ln the
natural logarithm. The dimensionless groups use R = R_eff, the Derjaguin radius of Chakraborty, thesis, eq 2.23
(1/R_eff = (1/r_i + 1/r_j)/2, i.e. R_eff = 2R*) for two spheres, and the sphere radius for a sphere
against a wall (Mikami's sphere–plane fit is written with the sphere radius; see ``WALL_B_LOG``).
"""

import math

__all__ = ["mikami_coefficients", "mikami_force", "mikami_rupture_distance", "saturation_vapour_pressure",
           "relative_humidity_to_moisture", "moisture_to_bridge_volume", "WALL_B_LOG", "R_VAPOUR"]

#: Coefficient of ln V̂ in Mikami's sphere–wall B. Chakraborty, thesis (eq 2.20) and physics-notes §6 print -0.12;
#: with it the sphere–plane force at contact for θ = 0, V̂ = 1e-4 is 10.0 π R γ_l, 2.5 times the
#: capillary limit 4πRγ_l that the same notes require. Mikami et al. (1998) give -0.012 (a lost zero
#: in the seed), which yields 3.77 π R γ_l (within 6 % of 4). taichidem uses -0.012; pass
#: ``wall_b_log=-0.12`` to ``CohesionLiquidBridge`` to reproduce the seed's printed value.
WALL_B_LOG = -0.012

#: Specific gas constant of water vapour [J/(kg K)] (Chakraborty, thesis).
R_VAPOUR = 461.5


def mikami_coefficients(V_hat, theta, wall=False, wall_b_log=WALL_B_LOG):
    """(A, B, C, ĥ_c) of Mikami's fit for the dimensionless volume V̂ = V_b/R³ and contact angle θ [rad]."""
    lv = math.log(V_hat)
    if wall:
        A = -1.9 * V_hat ** -0.51
        B = (-0.016 * lv - 0.76) * theta ** 2 + wall_b_log * lv + 1.2
        C = 0.013 * lv + 0.18
        hc = (0.22 * theta + 0.95) * V_hat ** 0.32
    else:
        A = -1.1 * V_hat ** -0.53
        B = (-0.34 * lv - 0.96) * theta ** 2 - 0.019 * lv + 0.48
        C = 0.0042 * lv + 0.078
        hc = (0.62 * theta + 0.99) * V_hat ** 0.34
    return A, B, C, hc


def mikami_force(gap, R, volume, surface_tension, theta, wall=False, wall_b_log=WALL_B_LOG):
    """Capillary force [N] (attractive magnitude) F = π R γ_l (exp(A ĥ + B) + C) at surface gap
    ``gap`` [m] (clamped at 0 while overlapping), 0 beyond the rupture distance. R: R_eff [m] for two
    spheres (2R*), the sphere radius for a wall."""
    A, B, C, hc = mikami_coefficients(volume / R ** 3, theta, wall, wall_b_log)
    hh = max(gap, 0.0) / R
    if hh > hc:
        return 0.0
    return math.pi * R * surface_tension * (math.exp(A * hh + B) + C)


def mikami_rupture_distance(R, volume, theta, wall=False):
    """Rupture gap h_c = R ĥ_c [m] (Lian et al. via Mikami)."""
    return R * mikami_coefficients(volume / R ** 3, theta, wall)[3]


def saturation_vapour_pressure(T):
    """Saturation vapour pressure of water e_w [Pa] at temperature T [K] (Buck 1996, over water,
    ±0.05 % for 0–50 °C; 3169 Pa at 25 °C)."""
    t = T - 273.15
    return 611.21 * math.exp((18.678 - t / 234.5) * (t / (257.14 + t)))


def relative_humidity_to_moisture(relative_humidity, *, porosity=0.48, temperature=298.15,
                                  liquid_density=997.05, saturation_pressure=None):
    """Microscale moisture content w_c [-] from the relative humidity (Ma et al.; Chakraborty, thesis, eq 2.36):

        w_c = ν_p / (1 - ν_p) · RH e_w / (R_v T ρ_w)

    ``relative_humidity`` RH as a fraction in [0, 1] (0.5 for 50 % RH); ``porosity`` ν_p [-] of the
    particle assembly (Chakraborty, thesis: 0.48); ``temperature`` T [K]; ``liquid_density`` ρ_w [kg/m³] (water at
    25 °C); ``saturation_pressure`` e_w [Pa] (default :func:`saturation_vapour_pressure` (T)).
    RH e_w/(R_v T) is the vapour density, so w_c is a *volume* ratio: liquid volume per solid volume
    (void volume ν/(1-ν) per solid volume, times the liquid-per-gas volume of the saturated vapour).
    Chakraborty, thesis (Table 2.1) lists 100 w_c (in percent): 2.138e-3 % at 100 % RH.
    """
    if not (0.0 <= relative_humidity <= 1.0):
        raise ValueError(f"relative_humidity={relative_humidity} must be a fraction in [0, 1]")
    if not (0.0 < porosity < 1.0):
        raise ValueError(f"porosity={porosity} must lie in (0, 1)")
    ew = saturation_vapour_pressure(temperature) if saturation_pressure is None else float(saturation_pressure)
    return porosity / (1.0 - porosity) * relative_humidity * ew / (R_VAPOUR * temperature * liquid_density)


def moisture_to_bridge_volume(moisture_content, r_i, r_j=None):
    """Liquid bridge volume V_b [m³] of a contact after Shi & McCarthy (Chakraborty, thesis, eq 2.24):
    V_b = V_bi + V_bj, V_bi = L_i/2 (1 - sqrt(1 - r_j²/(r_i + r_j)²)), with L_i = w_c (4/3) π r_i³ the
    liquid volume carried by particle i (w_c: liquid volume per solid volume, see
    :func:`relative_humidity_to_moisture`). ``r_j=None`` means r_j = r_i; ``r_j=math.inf`` is a wall
    (which carries no liquid: V_b = L_i/2)."""
    r_j = r_i if r_j is None else r_j
    L_i = moisture_content * 4.0 / 3.0 * math.pi * r_i ** 3
    if math.isinf(r_j):
        return 0.5 * L_i
    L_j = moisture_content * 4.0 / 3.0 * math.pi * r_j ** 3
    V_i = 0.5 * L_i * (1.0 - math.sqrt(1.0 - r_j ** 2 / (r_i + r_j) ** 2))
    V_j = 0.5 * L_j * (1.0 - math.sqrt(1.0 - r_i ** 2 / (r_i + r_j) ** 2))
    return V_i + V_j
