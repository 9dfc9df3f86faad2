"""Reading `.npz` files into plain dicts, with one clear error for anything that is not one, and the checks of the
arrays read (numbers, strings, shapes) that name the file and the key."""

from __future__ import annotations

import zipfile
import zlib
from pathlib import Path

import numpy as np

_READ_ERRORS = (zipfile.BadZipFile, zlib.error, OSError, EOFError, ValueError, KeyError, NotImplementedError)
"""What numpy and zipfile raise on a damaged archive: bad zip directory or CRC, broken deflate stream, truncated
member, bad .npy header, a member the directory names but the file lacks, an unsupported compression method."""


def read_npz(path) -> dict[str, np.ndarray]:
    """All arrays of the `.npz` at `path` (no pickles); FileNotFoundError / ValueError naming the file.

    Raises:
        FileNotFoundError: no file at `path`.
        IsADirectoryError: `path` is a folder.
        ValueError: not a readable `.npz` archive (truncated, corrupted, a single `.npy`, pickled objects).
    """
    path = Path(path)
    if path.is_dir():
        raise IsADirectoryError(f"{path}: is a directory; expected an .npz file")
    if not path.is_file():
        raise FileNotFoundError(f"{path}: file not found")
    # Our own handle, closed whatever happens (numpy leaks the one it opens when the archive is unreadable).
    with open(path, "rb") as handle:
        try:
            data = np.load(handle, allow_pickle=False)
            if not isinstance(data, np.lib.npyio.NpzFile):
                raise ValueError(f"{path}: holds a single array, expected an .npz archive of named arrays")
            with data:
                arrays = {key: data[key] for key in data.files}
        except _READ_ERRORS as error:
            if str(path) in str(error):
                raise
            raise ValueError(f"{path}: not a readable .npz file ({type(error).__name__}: {error})") from None
    odd = sorted(key for key, value in arrays.items() if not isinstance(value, np.ndarray))
    if odd:  # numpy hands back the raw bytes of a member that is not an .npy array
        raise ValueError(f"{path}: not a readable .npz file (members {odd} are not .npy arrays)")
    return arrays


def numeric_array(path, key: str, value, *, ndim: int | None = None) -> np.ndarray:
    """`value` (the array stored under `key`) as a numeric (bool, integer or float) array of `ndim` dimensions.

    Raises ValueError naming the file, the key, what was found and what was expected.
    """
    array = np.asarray(value)
    if array.dtype.kind not in "biuf":
        raise ValueError(f"{path}: {key}: dtype {array.dtype} found, expected numbers")
    if ndim is not None and array.ndim != ndim:
        expected = "a single number" if ndim == 0 else f"{ndim} dimensions"
        raise ValueError(f"{path}: {key}: shape {array.shape} found, expected {expected}")
    return array


def string_array(path, key: str, value, *, ndim: int) -> np.ndarray:
    """`value` as an array of strings of `ndim` dimensions (0: one string); ValueError naming the file and key."""
    array = np.asarray(value)
    if array.dtype.kind not in "US":
        raise ValueError(f"{path}: {key}: dtype {array.dtype} found, expected text")
    if array.ndim != ndim:
        expected = "one string" if ndim == 0 else f"a list of strings ({ndim} dimension{'s' * (ndim != 1)})"
        raise ValueError(f"{path}: {key}: shape {array.shape} found, expected {expected}")
    return array
