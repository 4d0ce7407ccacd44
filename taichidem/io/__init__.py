"""Input/output: HDF5 runs (H5MD-style, with an XDMF sidecar for ParaView), checkpoints, VTK/PVD and
LIGGGHTS dump exports (for OVITO)."""
from .hdf5 import WriterHDF5, open_run, Run, WallTrack, repair, RunFileError, OutputError
from .xdmf import write_xdmf
from .checkpoint import save_checkpoint, load_checkpoint, read_checkpoint, restore, Checkpointer
from .vtk import export_vtp, write_vtp, write_pvd
from .dump import export_dump, write_dump

__all__ = ["WriterHDF5", "open_run", "Run", "WallTrack", "repair", "RunFileError", "OutputError", "write_xdmf", "save_checkpoint",
           "load_checkpoint", "read_checkpoint", "restore", "Checkpointer", "export_vtp", "write_vtp",
           "write_pvd", "export_dump", "write_dump"]
