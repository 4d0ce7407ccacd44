"""Agglomeration of cohesive powder from the graph of enduring contacts.

Follows Chakraborty (thesis, *Computational Studies of the Effect of Moisture on Powder Bed Quality
in Metal Additive Manufacturing*), §4.5.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from taichidem.metrics._validation import as_pairs
from taichidem.metrics.graph import connected_components

__all__ = ["Agglomeration", "agglomeration"]


@dataclass(frozen=True)
class Agglomeration:
    """Agglomeration state of the counted particles.

    Attributes
    ----------
    percent_agglomerated : float [%]
        Share of counted particles with at least ``min_enduring_contacts`` enduring contacts
        (Chakraborty's thesis: "more than two", i.e. >= 3).
    percent_in_clusters : float [%]
        Share of counted particles in clusters of at least ``min_cluster_size`` particles.
    enduring_contacts : array (N,) of int
        Enduring contacts of every particle.
    labels : array (N,) of int
        Cluster (connected component of the enduring-contact graph) of every particle.
    cluster_sizes : array (K,) of int
        Sizes of all clusters with >= 2 particles, largest first (particles outside the counted
        set belong to clusters too).
    size_values, size_counts : arrays of int
        Cluster-size distribution: ``size_counts[k]`` clusters hold ``size_values[k]`` particles
        (singletons included).
    """

    percent_agglomerated: float
    percent_in_clusters: float
    enduring_contacts: np.ndarray
    labels: np.ndarray
    cluster_sizes: np.ndarray
    size_values: np.ndarray
    size_counts: np.ndarray


def agglomeration(pairs, n_particles, *, enduring=None, contact_age=None, age_threshold=None, mask=None,
                  min_enduring_contacts=3, min_cluster_size=2) -> Agglomeration:
    """Percentage of agglomerated particles and cluster statistics from enduring cohesive contacts.

    A contact is enduring when ``enduring`` is True for it, or when its age is at least
    ``age_threshold``. Chakraborty's thesis calls a contact enduring when the liquid-bridge (cohesive) force
    exceeds the repulsive normal force: pass ``enduring = cohesive_force > repulsive_force``.
    Particle-wall contacts (second index -1) are ignored.

    Parameters
    ----------
    pairs : array (M, 2) of int
        Current contacts, each unordered pair once.
    n_particles : int
        Number of particles N.
    enduring : array (M,) of bool or None
        Per-contact enduring flag.
    contact_age : array (M,) [s] or None
        Time since each contact formed (with ``age_threshold``).
    age_threshold : float [s] or None
        Minimum age of an enduring contact.
    mask : array (N,) of bool or None
        Particles counted in the percentages (the geometry bin of Chakraborty's thesis); their contacts with
        particles outside still count.
    min_enduring_contacts : int
        Enduring contacts that make a particle agglomerated (3: "more than two").
    min_cluster_size : int
        Cluster size for ``percent_in_clusters``.

    Returns
    -------
    Agglomeration
    """
    n = int(n_particles)
    e = as_pairs("pairs", pairs, n, allow_negative_second=True)
    if (enduring is None) == (contact_age is None):
        raise ValueError("give exactly one of enduring (bool per contact) or contact_age with age_threshold")
    if enduring is not None:
        flag = np.asarray(enduring)
        if flag.shape != (e.shape[0],) or flag.dtype != bool:
            raise ValueError(f"enduring must be a boolean array of shape ({e.shape[0]},), got {flag.shape}, {flag.dtype}")
    else:
        age = np.asarray(contact_age, dtype=np.float64)
        if age.shape != (e.shape[0],):
            raise ValueError(f"contact_age must have shape ({e.shape[0]},) in [s], got {age.shape}")
        if age_threshold is None or not float(age_threshold) >= 0.0:
            raise ValueError(f"age_threshold must be >= 0 s with contact_age, got {age_threshold!r}")
        flag = age >= float(age_threshold)
    if mask is None:
        counted = np.ones(n, dtype=bool)
    else:
        counted = np.asarray(mask)
        if counted.shape != (n,) or counted.dtype != bool:
            raise ValueError(f"mask must be a boolean array of shape ({n},), got {counted.shape}, {counted.dtype}")
    if int(min_enduring_contacts) < 1 or int(min_cluster_size) < 1:
        raise ValueError(f"min_enduring_contacts and min_cluster_size must be >= 1, got "
                         f"{min_enduring_contacts!r}, {min_cluster_size!r}")
    keep = flag & (e[:, 1] >= 0)
    ed = e[keep]
    n_end = np.bincount(ed.ravel(), minlength=n).astype(np.int64)
    labels = connected_components(n, ed)
    sizes = np.bincount(labels)
    size_of = sizes[labels]
    n_counted = int(counted.sum())
    if n_counted:
        pa = 100.0 * np.count_nonzero(counted & (n_end >= int(min_enduring_contacts))) / n_counted
        pc = 100.0 * np.count_nonzero(counted & (size_of >= int(min_cluster_size))) / n_counted
    else:
        pa = pc = float("nan")
    values, counts = np.unique(sizes, return_counts=True)
    return Agglomeration(percent_agglomerated=float(pa), percent_in_clusters=float(pc), enduring_contacts=n_end,
                         labels=labels, cluster_sizes=np.sort(sizes[sizes >= 2])[::-1].astype(np.int64),
                         size_values=values.astype(np.int64), size_counts=counts.astype(np.int64))
