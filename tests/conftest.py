"""Shared fixtures: the real MakeHuman avatar (skipped when absent) and tiny built assets."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

REPO = Path(__file__).resolve().parents[1]
SHARED_ASSETS = REPO.parent / "shared" / "assets"
MAKEHUMAN = SHARED_ASSETS / "makehuman_female" / "mh_female_ponytail.glb"
REFERENCE = REPO / "assets_src" / "reference_avatar.glb"


@pytest.fixture(scope="session")
def makehuman_path() -> Path:
    """Path of the shared CC0 MakeHuman avatar, or skip when ../shared/assets is absent."""
    if not MAKEHUMAN.is_file():
        pytest.skip(f"shared test data not present: {MAKEHUMAN} (a clone without ../shared/assets skips this)")
    return MAKEHUMAN


@pytest.fixture(scope="session")
def reference_path() -> Path:
    """Path of the project's generated reference avatar, or skip if not generated yet."""
    if not REFERENCE.is_file():
        pytest.skip(f"reference avatar not generated: {REFERENCE}")
    return REFERENCE


@pytest.fixture(scope="session")
def main_job(reference_path, tmp_path_factory):
    """``(exit code, report, out dir)`` of recipes/realtime.toml on the reference avatar.

    Session-wide: the main job takes over a minute, and tests/recipe and tests/client
    both check its output, so it runs once per session.
    """
    from pipeline.recipe.runner import run_recipe

    out = tmp_path_factory.mktemp("main_job")
    return run_recipe(REPO / "recipes" / "realtime.toml", out, quiet=True, progress=False)


@pytest.fixture(scope="session")
def validator_ready():
    """The Khronos glTF validator, installed once, or skip (``.ci/run`` installs it from npm)."""
    from pipeline.gltf.validator import ValidatorUnavailable, ensure_validator

    try:
        ensure_validator()
    except ValidatorUnavailable as e:
        pytest.skip(f"Khronos glTF validator unavailable: {e}")


@pytest.fixture()
def skinned_asset():
    """A two-joint skinned strip with a morph target, built in code (no files)."""
    from tests.builders import skinned_strip

    return skinned_strip()


@pytest.fixture()
def rng():
    return np.random.default_rng(0)


def pytest_addoption(parser):
    g = parser.getgroup("fuzz", "property-based fuzz of bad input (tests/fuzz, issue 13)")
    g.addoption("--fuzz-long", action="store_true", help="Run the long fuzz (thousands of cases, the big avatars too; tests marked fuzz_long).")
    g.addoption("--fuzz-cases", type=int, default=10_000, help="Total cases of the long fuzz (default 10,000).")
    g.addoption("--fuzz-seed", type=int, default=13, help="Hypothesis seed of the fuzz (fixed, so runs repeat).")
    g.addoption("--fuzz-save", default=None, help="Folder for one file per failure class (default: under pytest's basetemp).")


def pytest_configure(config):
    config.addinivalue_line("markers", "fuzz_long: the long fuzz run; skipped unless --fuzz-long")
    config.addinivalue_line("markers", "client: three.js in headless Chromium (tests/client); skipped without Chromium, node or the npm packages; -m 'not client' deselects")
    config.addinivalue_line("markers", "blender: cross-checks against Blender/Cycles; skipped without a Python with bpy (AVATAR_PIPELINE_BLENDER_PYTHON)")


def pytest_collection_modifyitems(config, items):
    if config.getoption("--fuzz-long"):
        return
    skip = pytest.mark.skip(reason="long fuzz: run with --fuzz-long")
    for item in items:
        if "fuzz_long" in item.keywords:
            item.add_marker(skip)
