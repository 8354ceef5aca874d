"""Output paths checked before any work: a sweep or a validation that runs for minutes and then
cannot write its result loses it, so the place it will write is tried first (its folder exists,
is a folder, and takes a new file), and a refusal names the parameter, the path and the cause."""

from __future__ import annotations

import os
import tempfile

__all__ = ["check_output_path"]


def check_output_path(path, parameter: str, suffixes: tuple[str, ...] | None = None) -> str:
    """``path`` as a string, or a ``ValueError`` naming ``parameter`` if a result could not be
    written there: a wrong suffix, an existing folder (for a file), a missing folder, or a folder
    that takes no new file (read-only, a pseudo-filesystem such as /proc). The probe writes and
    removes one empty temporary file beside it."""
    text = os.fspath(path) if isinstance(path, os.PathLike) else path
    if not isinstance(text, str) or not text:
        raise ValueError(f"{parameter}: expected a file name, got {path!r}")
    if suffixes is not None and not text.endswith(suffixes):
        raise ValueError(f"{parameter}: expected a file name ending in {', '.join(suffixes)}, got {text!r}")
    if os.path.isdir(text) and not text.endswith(".zarr"):
        raise ValueError(f"{parameter}: {text!r} is a folder; give a file name in it")
    folder = os.path.dirname(os.path.abspath(text))
    if not os.path.exists(folder):
        raise ValueError(f"{parameter}: the folder {folder!r} of {text!r} does not exist")
    if not os.path.isdir(folder):
        raise ValueError(f"{parameter}: {folder!r} (the folder of {text!r}) is not a folder")
    try:
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".powerbalance-probe-"):
            pass
    except OSError as error:
        raise ValueError(f"{parameter}: cannot write in {folder!r} ({error.strerror or error})") from None
    return text
