"""Bed-quality metrics: pure numpy functions on snapshots plus thin triggered operations."""

from taichidem.metrics.agglomeration import Agglomeration, agglomeration
from taichidem.metrics.energy import (
    contact_overlaps,
    max_relative_overlap,
    rotational_kinetic_energy,
    translational_kinetic_energy,
)
from taichidem.metrics.flow import count_in_box, heap_mass, in_box, mass_flow_rate, mass_in_box, removed_fraction
from taichidem.metrics.graph import connected_components
from taichidem.metrics.packing import (
    GridPacking,
    core_packing_fraction,
    packing_fraction_box,
    packing_fraction_grid,
    packing_fraction_profile,
    sphere_box_volume,
    void_fraction_box,
)
from taichidem.metrics.operations import MetricRecorder, evaluate_run
from taichidem.metrics.repose import HeapAngles, heap_repose_angle, recoater_heap_repose_angle, slope_angle
from taichidem.metrics.stress import axial_stresses, bin_stress, particle_stress
from taichidem.metrics.structure import (
    ForceDistribution,
    Zone,
    classify_zones,
    coordination_by_cell,
    coordination_numbers,
    find_rattlers,
    force_distribution,
    mean_coordination_number,
    mean_diameter_by_cell,
)
from taichidem.metrics.units import METRIC_UNITS, Metrics, as_table, unit_of, units_of
from taichidem.metrics.surface import (
    EmptyPatches,
    Roughness,
    autocorrelation,
    correlation_length,
    coverage,
    empty_patches,
    normalised_profile,
    roughness,
    surface_height_map,
    surface_profile,
)

__all__ = [
    "MetricRecorder", "evaluate_run",
    "Agglomeration", "agglomeration",
    "contact_overlaps", "max_relative_overlap", "rotational_kinetic_energy", "translational_kinetic_energy",
    "count_in_box", "heap_mass", "in_box", "mass_flow_rate", "mass_in_box", "removed_fraction",
    "connected_components",
    "GridPacking", "core_packing_fraction", "packing_fraction_box", "packing_fraction_grid", "packing_fraction_profile",
    "sphere_box_volume", "void_fraction_box",
    "HeapAngles", "heap_repose_angle", "recoater_heap_repose_angle", "slope_angle",
    "axial_stresses", "bin_stress", "particle_stress",
    "ForceDistribution", "Zone", "classify_zones", "coordination_by_cell", "coordination_numbers",
    "find_rattlers", "force_distribution", "mean_coordination_number", "mean_diameter_by_cell",
    "EmptyPatches", "Roughness", "autocorrelation", "correlation_length", "coverage", "empty_patches",
    "normalised_profile", "roughness", "surface_height_map", "surface_profile",
    "METRIC_UNITS", "Metrics", "as_table", "unit_of", "units_of",
]
