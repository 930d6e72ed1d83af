"""The fuzz worker: a long-lived subprocess that runs CLI cases in-process.

Started by :class:`tests.fuzz.harness.Worker` as ``python -m tests.fuzz.worker PROTO_FD``.
It reads one JSON request per line on stdin and answers one JSON line on ``PROTO_FD``
(fd 1 is pointed at /dev/null so that stray C-level prints cannot corrupt the protocol).
Requests:

- ``{"op": "cli", "argv": [...]}``: ``pipeline.cli.main(argv)`` with ``sys.stdout`` and
  ``sys.stderr`` captured;
- ``{"op": "roundtrip", "path": P, "out": Q}``: ``pipeline.gltf.io.load(P)`` then ``save``
  to ``Q``; an :class:`InputError` from either is reported as exit 2 with the line the CLI
  would print (``error: <e>``), success as exit 0.

Answer: ``{"code", "stdout", "stdout_len", "stderr", "exception", "exc_type", "seconds",
"peak_rss_mb"}``; ``exception`` is the formatted traceback of anything that escaped
(``BaseException``, so ``MemoryError``/``RecursionError``/``SystemExit`` included).

Memory limit (2 GB per case): ``RLIMIT_AS`` is set once, after every module the cases
use is imported and a warm-up case has run, to the measured idle virtual size plus
``FUZZ_MEM_LIMIT`` bytes (default 2 GiB).  Address space, not RSS, because only a hard
limit stops a runaway allocation before it takes the machine down (RSS is only seen after
the fact, and a 58 TiB ``np.zeros`` never touches its pages); the worker is
single-threaded while a case runs, so the virtual size above idle is what the case
mapped.  Measured here (Python 3.11, numpy, pygltflib, pydantic, Pillow imported; the
recipe model built): idle VmSize 371 MiB, VmRSS 118 MiB, so the limit is ~2.4 GiB of
address space; a small seed case adds < 1 MB of peak RSS and the 2.5 MB MakeHuman avatar
~7 MB (inspect) / ~11 MB (round trip), far below the limit, so a case that reaches it is
allocating from a declared size, not from the data.  An allocation past the
limit raises ``MemoryError`` (numpy, Python) or, in C code that does not check malloc,
crashes the worker; both are failures.  Peak RSS (``VmHWM``, reset per case through
``/proc/self/clear_refs``) is reported as well.

Hangs: ``faulthandler.dump_traceback_later`` writes the stack to the worker's stderr log
shortly before the harness kills the worker at its time limit, so the report shows where
it hung.
"""

from __future__ import annotations

import contextlib
import faulthandler
import io
import json
import os
import resource
import sys
import time
import traceback
import warnings

MEM_LIMIT = int(os.environ.get("FUZZ_MEM_LIMIT", str(2 << 30)))
KEEP = 4000  # characters of stdout/stderr sent back


def _status() -> dict[str, int]:
    out = {}
    with open("/proc/self/status") as f:
        for line in f:
            k, _, v = line.partition(":")
            if k in ("VmSize", "VmRSS", "VmHWM", "VmData"):
                out[k] = int(v.split()[0]) * 1024
    return out


def _reset_peak() -> None:
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
    except OSError:
        pass


def _warm_up() -> None:
    """Import everything a case can reach and run one case, so the idle footprint is measured after it."""
    import tempfile

    import PIL.Image

    import pipeline.budget.check  # noqa: F401 - lazy import of `budget`
    import pipeline.recipe.schema as schema
    from pipeline.gltf import io as gltf_io
    from tests.builders import add_texture, pattern, skinned_strip

    PIL.Image.init()
    schema.recipe_model()
    a = skinned_strip()
    add_texture(a, pattern(8, 8, 0))
    with tempfile.TemporaryDirectory() as d:
        p = os.path.join(d, "warm.glb")
        gltf_io.save(a, p)
        _run_cli(["inspect", p, "--json"])
        _run_roundtrip(p, os.path.join(d, "out.glb"))


def _run_cli(argv: list[str]) -> tuple[int | None, str, str, BaseException | None]:
    from pipeline.cli import main

    out, err = io.StringIO(), io.StringIO()
    code, exc = None, None
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(argv)
        except BaseException as e:  # noqa: BLE001 - what escaped is the finding
            exc = e
            traceback.print_exc(file=err)
    return code, out.getvalue(), err.getvalue(), exc


def _run_roundtrip(path: str, out_path: str) -> tuple[int | None, str, str, BaseException | None]:
    from pipeline.errors import InputError
    from pipeline.gltf import io as gltf_io

    err = io.StringIO()
    code, exc = None, None
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
        try:
            asset = gltf_io.load(path)
            gltf_io.save(asset, out_path)
            code = 0
        except InputError as e:
            print(f"error: {e}", file=sys.stderr)
            code = 2
        except BaseException as e:  # noqa: BLE001
            exc = e
            traceback.print_exc(file=sys.stderr)
    return code, "", err.getvalue(), exc


def _selftest(what: str):
    """Misbehave on purpose, so tests can show the harness catches each kind of failure."""
    if what == "segfault":
        import ctypes

        ctypes.string_at(0)
    elif what == "hang":
        while True:
            time.sleep(0.05)
    elif what == "memory":
        import numpy as np

        try:  # untouched pages: fails at once under the limit instead of filling RAM
            block = np.empty(MEM_LIMIT + (256 << 20), np.uint8)
        except MemoryError as e:
            return None, "", "MemoryError", e
        return 0, "", f"allocated {block.nbytes >> 20} MiB", None
    elif what == "exit0":
        return 0, "", "", None
    return None, "", f"unknown selftest {what!r}", None


def _fresh_warnings() -> None:
    # a CLI run is a fresh process: "default" warnings show once per run, not once per worker
    warnings._filters_mutated()  # noqa: SLF001 - invalidates every module's __warningregistry__


def main() -> None:
    proto = os.fdopen(int(sys.argv[1]), "w", buffering=1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    faulthandler.enable(file=sys.stderr, all_threads=True)
    hang_dump = float(os.environ.get("FUZZ_HANG_DUMP", "19"))
    _warm_up()
    idle = _status()
    limit = idle["VmSize"] + MEM_LIMIT
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    resource.setrlimit(resource.RLIMIT_AS, (limit if hard == resource.RLIM_INFINITY else min(limit, hard), hard))
    proto.write(json.dumps({"ready": True, "pid": os.getpid(), "idle": idle, "rlimit_as": limit}) + "\n")
    for line in sys.stdin:
        req = json.loads(line)
        print(f"=== case {req.get('id')} {req.get('op')}", file=sys.stderr, flush=True)
        _fresh_warnings()
        _reset_peak()
        faulthandler.dump_traceback_later(hang_dump, exit=False)
        t0 = time.perf_counter()
        if req["op"] == "cli":
            code, out, err, exc = _run_cli(req["argv"])
        elif req["op"] == "roundtrip":
            code, out, err, exc = _run_roundtrip(req["path"], req["out"])
        elif req["op"] == "selftest":
            code, out, err, exc = _selftest(req["what"])
        else:
            code, out, err, exc = None, "", f"unknown op {req['op']!r}", None
        seconds = time.perf_counter() - t0
        faulthandler.cancel_dump_traceback_later()
        st = _status()
        ans = {
            "id": req.get("id"),
            "code": code,
            "stdout": out[:KEEP],
            "stdout_len": len(out),
            "stdout_json": None,
            "stderr": err[:KEEP],
            "exception": None if exc is None else err[-KEEP:],
            "exc_type": None if exc is None else type(exc).__name__,
            "seconds": seconds,
            "peak_rss_mb": st.get("VmHWM", 0) / 2**20,
            "idle_rss_mb": idle["VmRSS"] / 2**20,
        }
        if req.get("want_json") and code == 0:
            ans["stdout_json"] = _strict_json_problem(out)
        exc = None
        proto.write(json.dumps(ans) + "\n")


def _strict_json_problem(text: str) -> str | None:
    """None when ``text`` is strict JSON (no NaN/Infinity tokens), else what is wrong."""

    def bad_constant(tok):
        raise ValueError(f"non-standard JSON token {tok}")

    try:
        doc = json.loads(text, parse_constant=bad_constant)
    except (ValueError, RecursionError) as e:
        return str(e)[:300]
    if not isinstance(doc, dict) or not {"file", "meshes", "totals"} <= set(doc):
        return "not the inspect document of DESIGN.md (file, meshes, totals)"
    return None


if __name__ == "__main__":
    main()
