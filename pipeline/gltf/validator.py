"""Run the Khronos glTF validator (the npm package ``gltf-validator``) on a file.

The validator is the reference for "valid glTF"; it ships as a JavaScript library
only (no CLI), so a tiny Node script drives it.  The package is installed once into
a cache folder (``$AVATAR_PIPELINE_CACHE`` or ``~/.cache/avatar-pipeline``) with npm.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

VALIDATOR_VERSION = "2.0.0-dev.3.10"
_SCRIPT = """
const v = require('gltf-validator'); const fs = require('fs');
const data = new Uint8Array(fs.readFileSync(process.argv[2]));
v.validateBytes(data, {maxIssues: 1000}).then(r => { process.stdout.write(JSON.stringify(r.issues)); })
 .catch(e => { console.error(String(e)); process.exit(3); });
"""


class ValidatorUnavailable(RuntimeError):
    """Node/npm are missing or the package could not be installed."""


def _cache() -> Path:
    return Path(os.environ.get("AVATAR_PIPELINE_CACHE", Path.home() / ".cache" / "avatar-pipeline")) / "gltf-validator"


_FAILED: list[str] = []


def ensure_validator() -> Path:
    """Install the validator package if needed; returns the folder holding the script.

    A failed install is remembered for the process, so a machine without the npm
    registry pays for one short attempt, not one per call.
    """
    if _FAILED:
        raise ValidatorUnavailable(_FAILED[0])
    node, npm = shutil.which("node"), shutil.which("npm")
    if not node or not npm:
        raise ValidatorUnavailable("Node.js and npm are not on PATH")
    folder = _cache()
    if not (folder / "node_modules" / "gltf-validator").is_dir():
        folder.mkdir(parents=True, exist_ok=True)
        cmd = [npm, "install", "--silent", "--no-audit", "--no-fund", "--fetch-retries=1", "--fetch-timeout=30000", "--prefix", str(folder), f"gltf-validator@{VALIDATOR_VERSION}"]
        try:
            r = subprocess.run(cmd, capture_output=True, text=True, timeout=180)
        except subprocess.TimeoutExpired:
            _FAILED.append("npm install gltf-validator timed out (no npm registry?)")
            raise ValidatorUnavailable(_FAILED[0]) from None
        if r.returncode != 0:
            _FAILED.append(f"npm install gltf-validator failed: {r.stderr.strip()[-300:]}")
            raise ValidatorUnavailable(_FAILED[0])
    (folder / "validate.js").write_text(_SCRIPT)
    return folder


def validate(path) -> dict:
    """Issues report: ``{"numErrors", "numWarnings", "numInfos", "messages": [...]}``."""
    folder = ensure_validator()
    r = subprocess.run(["node", str(folder / "validate.js"), str(Path(path).resolve())], capture_output=True, text=True, timeout=300, cwd=folder)
    if r.returncode != 0:
        raise RuntimeError(f"gltf-validator failed on {path}: {r.stderr.strip()[-500:]}")
    return json.loads(r.stdout)
