"""Output files written atomically: every writer of the tool (GLB, reports, images) goes through here."""

from __future__ import annotations

import os
import re
import tempfile
from pathlib import Path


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
