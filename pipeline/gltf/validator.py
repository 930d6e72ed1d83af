"""Run the Khronos glTF validator (the npm package ``gltf-validator``) on a file.

The validator is the reference for "valid glTF"; it ships as a JavaScript library
only (no CLI), so a tiny Node script drives it.  The package is installed once into
a cache folder (``$AVATAR_PIPELINE_CACHE`` or ``~/.cache/avatar-pipeline``) with npm.
"""

from __future__ import annotations

import json
import os
import selectors
import shutil
import subprocess
import time
from pathlib import Path

VALIDATOR_VERSION = "2.0.0-dev.3.10"
_SCRIPT = """
const v = require('gltf-validator'); const fs = require('fs');
const data = new Uint8Array(fs.readFileSync(process.argv[2]));
v.validateBytes(data, {maxIssues: 1000}).then(r => { process.stdout.write(JSON.stringify(r.issues)); })
 .catch(e => { console.error(String(e)); process.exit(3); });
"""

# One long-running process for many files: a path per line on stdin, one JSON line per path
# on stdout, in order ({"path", "numErrors", ..., "messages"} or {"path", "error"}).
_BATCH_SCRIPT = """
const v = require('gltf-validator'); const fs = require('fs'); const readline = require('readline');
const rl = readline.createInterface({input: process.stdin, terminal: false});
let chain = Promise.resolve();
const out = (o) => process.stdout.write(JSON.stringify(o) + '\\n');
rl.on('line', (p) => { chain = chain.then(async () => {
  if (!p) return;
  try {
    const data = new Uint8Array(fs.readFileSync(p));
    const r = await v.validateBytes(data, {maxIssues: 100, writeTimestamp: false});
    out(Object.assign({path: p}, r.issues));
  } catch (e) { out({path: p, error: String(e).slice(0, 500)}); }
}); });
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
    (folder / "validate_batch.js").write_text(_BATCH_SCRIPT)
    return folder


def validate(path) -> dict:
    """Issues report: ``{"numErrors", "numWarnings", "numInfos", "messages": [...]}``."""
    folder = ensure_validator()
    r = subprocess.run(["node", str(folder / "validate.js"), str(Path(path).resolve())], capture_output=True, text=True, timeout=300, cwd=folder)
    if r.returncode != 0:
        raise RuntimeError(f"gltf-validator failed on {path}: {r.stderr.strip()[-500:]}")
    return json.loads(r.stdout)


class BatchValidator:
    """Validate many files with one Node process (milliseconds per small file, not ~0.5 s).

    ``validate(path)`` returns the same report as :func:`validate`; a file the validator
    itself fails on gives ``{"error": ...}`` instead.  The process is restarted when it dies
    or a file takes longer than ``timeout`` seconds.  Use as a context manager or call
    :meth:`close`.

    Raises
    ------
    ValidatorUnavailable
        On construction, when Node or the package is missing.
    """

    def __init__(self, timeout: float = 60.0):
        self.folder = ensure_validator()
        self.timeout = timeout
        self._proc: subprocess.Popen | None = None
        self._buf = b""

    def _start(self) -> subprocess.Popen:
        if self._proc is None or self._proc.poll() is not None:
            self._proc = subprocess.Popen(
                ["node", str(self.folder / "validate_batch.js")],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                stderr=subprocess.DEVNULL,
                cwd=self.folder,
            )
            self._buf = b""
        return self._proc

    def _readline(self, proc: subprocess.Popen, deadline: float) -> bytes | None:
        with selectors.DefaultSelector() as sel:
            sel.register(proc.stdout, selectors.EVENT_READ)
            while b"\n" not in self._buf:
                left = deadline - time.monotonic()
                if left <= 0 or not sel.select(left):
                    return None
                chunk = os.read(proc.stdout.fileno(), 1 << 16)
                if not chunk:
                    return None
                self._buf += chunk
        line, self._buf = self._buf.split(b"\n", 1)
        return line

    def validate(self, path) -> dict:
        p = str(Path(path).resolve())
        if "\n" in p:
            raise ValueError(f"path with a newline: {p!r}")
        proc = self._start()
        try:
            proc.stdin.write(p.encode() + b"\n")
            proc.stdin.flush()
        except BrokenPipeError:
            self.close()
            return {"path": p, "error": "validator process died"}
        line = self._readline(proc, time.monotonic() + self.timeout)
        if line is None:
            self.close()
            return {"path": p, "error": f"validator gave no answer within {self.timeout:.0f} s (or died)"}
        return json.loads(line)

    def close(self) -> None:
        if self._proc is not None:
            if self._proc.poll() is None:
                self._proc.kill()
            self._proc.wait()
            for f in (self._proc.stdin, self._proc.stdout):
                try:
                    f.close()
                except OSError:
                    pass
            self._proc = None

    def __enter__(self) -> BatchValidator:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def validate_many(paths, timeout: float = 60.0) -> list[dict]:
    """Reports of :func:`validate` for many files, from one Node process."""
    with BatchValidator(timeout) as v:
        return [v.validate(p) for p in paths]
