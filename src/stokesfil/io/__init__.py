"""Reading and writing stokesfil output files (HDF5)."""

from stokesfil.io.hdf5 import H5Writer, describe, read

__all__ = ["H5Writer", "describe", "read"]
