"""Reading and writing stokesfil output files (HDF5), with checkpoints for restart."""

from stokesfil.io.hdf5 import (
    FileInUseError,
    H5Writer,
    NotResumable,
    describe,
    in_use,
    read,
    read_checkpoint,
)

__all__ = [
    "FileInUseError",
    "H5Writer",
    "NotResumable",
    "describe",
    "in_use",
    "read",
    "read_checkpoint",
]
