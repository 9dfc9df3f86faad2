"""Reading `.npz` files into plain dicts, with one clear error for anything that is not one."""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np


def read_npz(path) -> dict[str, np.ndarray]:
    """All arrays of the `.npz` at `path` (no pickles); FileNotFoundError / ValueError naming the file."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: file not found")
    try:
        data = np.load(path, allow_pickle=False)
    except (zipfile.BadZipFile, OSError, EOFError, ValueError) as error:
        raise ValueError(f"{path}: not a readable .npz file ({error})") from None
    if not isinstance(data, np.lib.npyio.NpzFile):
        raise ValueError(f"{path}: holds a single array, expected an .npz archive of named arrays")
    try:
        with data:
            return {key: data[key] for key in data.files}
    except (zipfile.BadZipFile, OSError, EOFError, ValueError) as error:
        raise ValueError(f"{path}: not a readable .npz file ({error})") from None
