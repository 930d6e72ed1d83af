"""Output files: every writer of the tool (GLB, reports, images) goes through here.

:func:`check_output_dir` / :func:`check_output_file` refuse an output that cannot be
written before a command loads or does anything; :func:`atomic_write` writes it.
"""

from __future__ import annotations

import os
import re
import tempfile
from pathlib import Path

from pipeline.errors import InputError


def _folder_name(folder: Path) -> str:
    text = str(folder)
    return text if text.endswith(os.sep) else text + os.sep


def _writable(folder: Path) -> bool:
    """Files can be created in ``folder`` (write and search permission, not a read-only mount)."""
    return os.access(folder, os.W_OK | os.X_OK, effective_ids=os.access in os.supports_effective_ids)


def check_output_dir(folder) -> Path:
    """Refuse, before any work, an output folder that cannot be written; returns it as a Path.

    The folder must be a folder or not exist yet, no component of its path may be a file,
    and it must be writable, or, when it does not exist yet, its nearest existing ancestor
    must be (so that it can be created).  Nothing is created here: a command that fails
    later leaves no empty folder behind.  Raises :class:`~pipeline.errors.InputError`
    naming the folder (``out/: output folder is a file``).
    """
    folder = Path(folder)
    name = _folder_name(folder)
    existing = folder
    while not os.path.lexists(existing) and existing.parent != existing:
        existing = existing.parent
    if not existing.is_dir():
        if existing == folder:
            raise InputError(name, None, "output folder is a file" if folder.is_file() else "output folder is not a folder")
        raise InputError(name, None, f"output folder is under a file ({existing})")
    if not _writable(existing):
        if existing == folder:
            raise InputError(name, None, "output folder is not writable")
        raise InputError(name, None, f"output folder cannot be created: {_folder_name(existing)} is not writable")
    return folder


def check_output_file(path) -> Path:
    """:func:`check_output_dir` for the folder of the output file ``path``, which must not be a folder."""
    path = Path(path)
    check_output_dir(path.parent)
    if path.is_dir():
        raise InputError(path, None, "output file is a folder")
    return path


def atomic_write(path, data: bytes) -> None:
    """Write via a temp file in the same folder and rename, so readers never see half a file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; outputs get normal permissions
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def safe_stem(text: str, fallback: str, keep: str = "_.-") -> str:
    """``text`` as a file-name stem: runs of other characters become ``_``.

    Report attachments are named after sub-meshes, steps and poses, which may hold spaces,
    slashes or ``=``; ``keep`` lists the punctuation kept besides letters and digits, and
    ``fallback`` names a stem that would otherwise be empty.
    """
    return re.sub(f"[^A-Za-z0-9{re.escape(keep)}]+", "_", text).strip("_") or fallback
