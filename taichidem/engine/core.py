"""The Engine: one ``@ti.data_oriented`` class composed of the rooms of this package.

One engine instance is compiled for one scene layout (materials, walls, contact-model terms, periodic
axes, :class:`~taichidem.engine.EngineOptions`): everything a scene does not use is excluded at compile
time with ``ti.static``. Coefficients (contact tables, wall poses) live in fields and change without
recompilation. The constructor declares every field of the engine in one field tree (the meshes'
too); the neighbour entries (:class:`~taichidem.engine.NeighbourList`) are allocated apart, since they
grow.
"""
import taichi as ti

from ..models.base import contact_type
from .contacts import ContactPass
from .drivers import BlockDrivers
from .grid import CellGrid
from .integrator import Integrator
from .neighbours import NeighbourBuild
from .options import EngineOptions
from .particles import ParticleStore
from .scheduling import Scheduling
from .wall_contact import WallContact

__all__ = ["Engine", "list_layout"]


def list_layout(model, half_list) -> bool:
    """The neighbour-list layout for ``model``: ``True`` the half list (each pair once, in its owner's
    row), ``False`` the full list (each pair from both sides). ``half_list=None`` (default) takes the
    half list whenever the model can be evaluated once per pair (``ContactModel.once_per_pair``: every
    term pair-symmetric or with a per-side torque, which is every shipped term); ``True`` on a model
    that cannot is a ValueError."""
    if half_list is None:
        return bool(model.once_per_pair)
    if half_list and not model.once_per_pair:
        bad = [t.name for t in model.terms if not (t.pair_symmetric or t.per_side_torque)]
        raise ValueError(f"Simulation: half_list=True needs a model evaluable once per pair (every term "
                         f"pair_symmetric or per_side_torque, models.Term); {', '.join(bad)} is neither")
    return bool(half_list)


@ti.data_oriented
class Engine(ParticleStore, CellGrid, NeighbourBuild, ContactPass, WallContact, Integrator, BlockDrivers,
             Scheduling):
    """Taichi fields and kernels of one simulation.

    Parameters
    ----------
    capacity: particle slots [particles]. real: the floating type. model: the compiled
    :class:`~taichidem.models.ContactModel`. walls: ``(wall, material index)`` pairs. lo, hi: box [m].
    periodic: three flags. gravity [m/s^2]. cell_size [m]: at least the largest interaction range plus
    the skin. cut_extra [m]: skin plus reach, added to r_i + r_j for the list. reach [m]: the model's
    interaction range beyond touch. pose_block: steps per block of wall poses. body_forces: objects
    with a ``@ti.func force(engine, a)`` [N]. mesh_bin_size [m]: the mesh walls' bin size.
    half_list: the list layout (True: half list). static_walls: per wall, True if it has no motion.
    options: :class:`~taichidem.engine.EngineOptions` (default: ``EngineOptions()``).
    """

    list_layout = staticmethod(list_layout)

    def __init__(self, *, capacity: int, real, model, walls, n_materials: int, lo, hi, periodic, gravity,
                 cell_size: float, cut_extra: float, reach: float, pose_block: int, body_forces=(),
                 mesh_bin_size: float = 1e-4, static_walls=(), half_list=False,
                 options: EngineOptions | None = None):
        if options is None:
            options = EngineOptions()
        if not isinstance(options, EngineOptions):
            raise TypeError(f"Engine: options={options!r} (Simulation's engine_options) must be a "
                            f"taichidem.engine.EngineOptions")
        self.options = options
        self.real = real
        self._spacers = []
        self.N = int(capacity)
        self.model = model
        self._init_wall_layout(walls, static_walls)
        self.body_forces = tuple(body_forces)   # objects with @ti.func force(engine, a) -> vec3 [N]
        self.rotation = bool(model.needs_rotation)
        self.H = max(1, model.history_size)
        self.has_history = model.history_size > 0
        # half list: each pair is listed once, in the row of its owner, which evaluates it and adds the
        # reaction to the partner's accumulator directly; pair-symmetric models only
        self.half = bool(list_layout(model, half_list))
        # the half list: the terms' own torque on the owner, minus it on the partner (a model with a
        # per-side torque term: the partner's own torque, ContactModel.evaluate_pair); the history seen
        # from the partner's side (the model's parity, per history component)
        self.pair_torque = self.half and bool(model.applies_torque)
        self.per_side = self.half and not model.pair_symmetric
        self.parity = tuple(model.history_parity()) if self.half else ()
        self._init_box(lo, hi, periodic, cell_size)
        self.gravity = [float(g) for g in gravity]
        self.reach = float(reach)
        self.cut_extra = float(cut_extra)
        self.C = contact_type(real)
        #: steps per block of wall poses (the pose fields hold pose_block + 1 rows)
        self.pose_block = int(pose_block)
        self.v3 = ti.types.vector(3, real)
        self._init_scheduling()
        # the fields, in one tree; the spacers keep the atomically written ones on cache lines of their own
        self._init_particle_fields()
        self._init_sort_fields()
        self._init_row_fields()
        self._init_half_sums()
        self._init_span_fields()
        self._init_cell_fields()
        self._init_count()
        self._init_build_counters()
        self._spacer()
        self._init_displacement()
        self._spacer()
        # per pose index of the block: bound [m] on the mesh-wall motion since the mesh candidate lists
        # were built (0 without moving meshes); the block kernels' rebuild test reads it
        self.mesh_motion = ti.field(ti.f64, self.pose_block + 1)
        self._init_block_phase_fields()
        self._init_total()
        self._init_rebuild_phase_fields()
        self._init_permutation_temporaries()
        self._init_wall_fields()
        self.dt = ti.field(real, ())
        self.meshes = [w for w in self.wall_objs if getattr(w, "kind", "") == "mesh"]
        for msh in self.meshes:
            msh._allocate(self.N, real, self.H, mesh_bin_size)
