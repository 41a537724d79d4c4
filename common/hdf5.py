"""Opening an HDF5 file so that every way it can be wrong (missing, a folder, interrupted, not HDF5, damaged
bytes found while reading) ends as one UserError that names the file and says what to do.

Imports tasks/ (UserError) only; imported by 01_data.py, whose open_dataset adds the layout checks.
"""
import os

import h5py

from tasks import UserError


class File(h5py.File):
    """An open file. HDF5's own errors while reading it (a damaged file: "wrong B-tree signature", a failed
    inflate) leave the `with` block as one UserError naming the file."""

    def __exit__(self, kind, e, tb):
        super().__exit__(kind, e, tb)
        if kind is not None and hdf5_error(e):
            raise damaged(self.path, e) from e


def hdf5_error(e):
    """Whether an exception is HDF5's about a file's bytes (h5py raises OSError, RuntimeError, or a KeyError
    "Unable to ... open object" for a damaged header), not a bug's KeyError."""
    return isinstance(e, (OSError, RuntimeError)) or (isinstance(e, KeyError) and "Unable to" in str(e))


def damaged(path, e):
    return UserError(f"{path} is damaged: HDF5 could not read it ({type(e).__name__}: {str(e).strip(chr(39)).splitlines()[0][:120]}); "
                     f"remake it (collect or generate with --overwrite moves it aside) or pass another --dataset.")


def open_file(path, make):
    """Open `path` for reading; `make` is the command that creates such a file, for the error messages."""
    if os.path.isdir(path):
        raise UserError(f"{path} is a folder, not a dataset file; pass the .hdf5 file's path (e.g. data/coffee.hdf5).")
    if not os.path.exists(path):
        hint = " (a .partial file is there: that collection was interrupted)" if os.path.exists(path + ".partial") else ""
        raise UserError(f"no dataset at {path}{hint}; create it with {make}.")
    try:
        return File(path, "r")
    except OSError as e:
        raise UserError(f"{path} is not a readable HDF5 file ({e}); make the dataset again (collect or generate "
                        f"with --overwrite moves this one aside) or pass another --dataset.")
