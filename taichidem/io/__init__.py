"""Input/output: HDF5 runs, checkpoints and exports."""
