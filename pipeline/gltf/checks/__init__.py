"""One validation pass over a glTF 2.0 document before any of its data is read.

Why a pass of our own in front of the reader: the reader trusts the document's sizes
and indices to allocate and slice arrays, so a hostile or broken file must be stopped
before that (a declared count of 1e12, a negative ``byteStride``, a node that is its own
ancestor).  The checks follow the Khronos glTF-Validator and name its issue codes in the
messages (``UNRESOLVED_REFERENCE``, ``NODE_LOOP``, ``ACCESSOR_TOO_LONG``...), so a user
can look an error up and the two tools can be compared; codes the validator has no
name for start with ``AVATAR_``.  Every problem is an :class:`~pipeline.errors.InputError`
naming the file and the JSON place; the first one found is raised.

:func:`check_document` runs the document-level checks (:mod:`.schema`, :mod:`.layout`,
:mod:`.scene`); :mod:`.values` holds the checks of decoded arrays, which the reader
calls as it reads them.
"""

from __future__ import annotations

from pathlib import Path

from pipeline.gltf.checks import layout, scene, schema
from pipeline.gltf.checks.doc import Doc


def check_document(path, doc: dict, bin_length: int | None) -> Doc:
    """Check ``doc`` before reading; the result carries warnings and what the reader checks next.

    Raises
    ------
    InputError
        At the first problem, as ``<file>: <place>: <CODE>: <what is wrong>``.
    """
    d = Doc(Path(path), doc, bin_length)
    schema.check(d)
    layout.check(d)
    scene.check(d)
    return d
