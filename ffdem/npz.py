"""What the ``.npy`` headers inside an ``.npz`` file claim, read before any array.

A checkpoint or a saved model is an ``.npz``; numpy allocates an array from the
shape its header claims before it reads the data, so a crafted header that claims
10¹² entries would end in a bare ``MemoryError``. These helpers read only the
headers (a few hundred bytes each) so that the callers can refuse such a file by
name first.
"""

from __future__ import annotations

import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from .errors import InputError

#: One member's header: (shape, dtype, bytes stored for it in the archive).
Header = tuple[tuple[int, ...], "np.dtype[Any]", int]


def headers(path: Path) -> dict[str, Header]:
    """Shape, dtype and stored size of every array of the ``.npz`` at ``path``.

    Raises
    ------
    ValueError, zipfile.BadZipFile, OSError
        Not a readable ``.npz`` (the caller names the file in its own error).
    """
    out: dict[str, Header] = {}
    with zipfile.ZipFile(path) as z:
        for info in z.infolist():
            if not info.filename.endswith(".npy"):
                continue
            with z.open(info) as f:
                version = np.lib.format.read_magic(f)
                if version == (1, 0):
                    shape, _, dtype = np.lib.format.read_array_header_1_0(f)
                elif version == (2, 0):
                    shape, _, dtype = np.lib.format.read_array_header_2_0(f)
                else:  # ffdem writes 1.0; 3.0 is only for unicode field names
                    raise ValueError(f"member {info.filename}: .npy format {version}")
            out[info.filename[: -len(".npy")]] = (tuple(shape), dtype, int(info.file_size))
    return out


def check_claimed_sizes(path: Path, found: dict[str, Header], what: str) -> None:
    """:class:`InputError` naming ``what`` when a header claims more data than is stored.

    An uncompressed member stores its header and then exactly its data, so an
    array can never need more bytes than its member holds.
    """
    for name, (shape, dtype, stored) in found.items():
        claimed = int(np.prod(shape, dtype=object)) * dtype.itemsize
        if dtype.hasobject or claimed > stored:
            raise InputError(
                f"{what}: {path} is damaged or crafted: array {name!r} claims shape {shape} "
                f"of {dtype} ({claimed} bytes) but the file holds {stored} bytes for it"
            )


__all__ = ["Header", "check_claimed_sizes", "headers"]
