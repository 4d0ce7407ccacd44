"""Parameter studies (sweeps) and calibration: a base ``taichidem run`` config and its axes, one case per
process, run on this machine or on a Slurm cluster (submitit), gathered into one table with figures.

See docs/sweeps.md. Entry points: ``taichidem sweep STUDY.toml``, ``taichidem collect DIR``,
``taichidem calibrate CALIB.toml``.
"""
from .case import case_state, run_case
from .collect import collect
from .executors import prepare, run_local, submit_slurm, wait_slurm
from .study import Case, Sweep, SweepError, case_hash, dump_toml, load_sweep

__all__ = ["Case", "Sweep", "SweepError", "case_hash", "dump_toml", "load_sweep", "prepare", "run_local",
           "submit_slurm", "wait_slurm", "run_case", "case_state", "collect"]
