"""pytest plugin (``pytest11`` entry point ``avatar_pipeline``): golden-image render tests.

Kept import-light: pyrender and OpenImageIO load only when a fixture is used, because
pytest loads this plugin in every session of every project that installs the tool.
"""

from __future__ import annotations


def pytest_addoption(parser):
    group = parser.getgroup("avatar-pipeline")
    group.addoption(
        "--update-golden",
        action="store_true",
        default=False,
        help="avatar-pipeline: rewrite golden images from the obtained renders (the tests still fail so someone looks).",
    )
