"""The document under check: located errors with the validator's issue codes."""

from __future__ import annotations

from pathlib import Path

from pipeline.errors import InputError

# deeper JSON than this is refused: glTF itself nests about 7 levels, and deeper
# documents would exhaust Python's recursion in the JSON and schema layers
MAX_JSON_DEPTH = 64


class Doc:
    """The document under check, with located errors and typed lookups.

    Parameters
    ----------
    path
        The file, named in every error.
    doc
        The parsed JSON object.
    bin_length
        Byte length of the GLB binary chunk, or None when the file has none.
    """

    def __init__(self, path: Path, doc: dict, bin_length: int | None):
        self.path = path
        self.doc = doc
        self.bin_length = bin_length
        self.warnings: list[str] = []
        # mesh index -> joints in the smallest skin drawn with it (JOINTS_n must stay below)
        self.joint_limits: dict[int, int] = {}

    def err(self, place: str, code: str, message: str) -> InputError:
        return InputError(self.path, place, f"{code}: {message}")

    def array(self, name: str) -> list:
        """Top-level array ``name`` (already checked to be a list of objects)."""
        return self.doc.get(name) or []

    def count(self, name: str) -> int:
        return len(self.array(name))
