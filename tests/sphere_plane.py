"""A single sphere resting on (or rolling over) a plane wall, for the rolling and twisting tests (SI)."""
import math

import numpy as np

import taichidem as td

R = 1e-3          # [m]
RHO = 2500.0      # [kg/m^3]
E, NU = 1e7, 0.3  # [Pa], [-]: Rayleigh time 8.7e-5 s, so dt = 2e-5 s is 23 % of it
G = 9.81
DT = 2e-5
MASS = 4 / 3 * math.pi * R ** 3 * RHO
INERTIA = 0.4 * MASS * R ** 2
E_STAR = 1 / (2 * (1 - NU ** 2) / E)   # sphere and wall of the same material


def equilibrium_overlap(force):
    """Hertz overlap [m] carrying ``force`` [N]."""
    return (force / (4 / 3 * E_STAR * math.sqrt(R))) ** (2 / 3)


def sphere_on_plane(model, *, mu=0.5, mu_r=0.1, incline=0.0, v0=0.0, omega=(0.0, 0.0, 0.0), e=0.5):
    """Sphere on a plane through the origin tilted by ``incline`` [rad] about y (normal (-sin, 0, cos)),
    placed at the Hertz equilibrium overlap, with velocity ``v0`` [m/s] along the plane's x tangent."""
    mat = td.Material("grain", density=RHO, youngs_modulus=E, poisson_ratio=NU, restitution=e, friction=mu,
                      rolling_friction=mu_r)
    n = np.array([-math.sin(incline), 0.0, math.cos(incline)])
    t = np.array([math.cos(incline), 0.0, math.sin(incline)])
    sc = td.Scene(bounds=((-0.05, -0.01, -0.01), (0.05, 0.01, 0.02)), gravity=(0, 0, -G))
    sc.add_wall(td.geometry.WallPlane(origin=[0, 0, 0], normal=n.tolist()), material=mat, name="plane")
    d = equilibrium_overlap(MASS * G * math.cos(incline))
    x0 = (R - d) * n
    sc.add_particles(positions=[x0.tolist()], radii=[R], material=mat, velocities=[(v0 * t).tolist()],
                     angular_velocities=[list(omega)])
    return td.Simulation(sc, model, dt=DT), n, t


def hm(**kw):
    M = td.models
    return M.ContactModel(normal=M.NormalHertz(), damping=M.DampingRestitution(), tangential=M.TangentialMindlin(), **kw)
