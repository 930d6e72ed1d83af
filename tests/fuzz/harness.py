"""Run fuzz cases in a persistent worker subprocess and judge them.

:class:`Worker` keeps one ``python -m tests.fuzz.worker`` process (see its docstring for
the protocol and the memory limit) and restarts it after a death or a hang, so a
segfault, ``MemoryError`` or endless loop in a case is a reported failure and never takes
pytest down.  :func:`judge` is the oracle of issue 13; :class:`Failures` collects its
verdicts by class so one run lists every class found (one example each) instead of
stopping at the first.
"""

from __future__ import annotations

import json
import math
import os
import selectors
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
CASE_TIMEOUT = 20.0  # seconds per command (issue 13)
MEM_LIMIT = 2 << 30  # bytes per command above the worker's idle footprint
START_TIMEOUT = 120.0


class Worker:
    """A persistent subprocess running cases in-process; restarted after a death or a hang."""

    def __init__(self, timeout: float = CASE_TIMEOUT, mem_limit: int = MEM_LIMIT):
        self.timeout = timeout
        self.mem_limit = mem_limit
        self.proc: subprocess.Popen | None = None
        self.hello: dict = {}
        self.starts = 0
        self._n = 0
        self._buf = b""
        self._log = tempfile.NamedTemporaryFile(prefix="fuzz-worker-", suffix=".log", delete=False)

    # ------------------------------------------------------------ process
    def _start(self) -> None:
        r, w = os.pipe()
        env = dict(os.environ, FUZZ_MEM_LIMIT=str(self.mem_limit), FUZZ_HANG_DUMP=str(max(self.timeout - 1.0, 0.5)))
        env.setdefault("PYOPENGL_PLATFORM", "egl")
        env["PYTHONPATH"] = os.pathsep.join([str(REPO)] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
        self._log.seek(0)
        self._log.truncate()
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "tests.fuzz.worker", str(w)],
            stdin=subprocess.PIPE,
            stdout=subprocess.DEVNULL,
            stderr=self._log,
            pass_fds=(w,),
            cwd=REPO,
            env=env,
        )
        os.close(w)
        self._r = r
        self._buf = b""
        self._eof = False
        self.starts += 1
        line = self._readline(time.monotonic() + START_TIMEOUT)
        if line is None:
            tail = self.log_tail()
            self.close()
            raise RuntimeError(f"fuzz worker did not start:\n{tail}")
        self.hello = json.loads(line)

    def _readline(self, deadline: float) -> bytes | None:
        with selectors.DefaultSelector() as sel:
            sel.register(self._r, selectors.EVENT_READ)
            while b"\n" not in self._buf:
                left = deadline - time.monotonic()
                if left <= 0 or not sel.select(left):
                    return None
                chunk = os.read(self._r, 1 << 16)
                if not chunk:
                    self._eof = True
                    return None
                self._buf += chunk
        line, self._buf = self._buf.split(b"\n", 1)
        return line

    def log_tail(self, n: int = 2500) -> str:
        self._log.flush()
        text = Path(self._log.name).read_text(errors="replace")
        last = text.rfind("=== case ")
        text = text[last:] if last >= 0 else text
        return text[-n:]

    def close(self) -> None:
        if self.proc is not None:
            if self.proc.poll() is None:
                self.proc.kill()
            self.proc.wait()
            if self.proc.stdin:
                try:
                    self.proc.stdin.close()
                except OSError:
                    pass
            os.close(self._r)
            self.proc = None

    def __del__(self):
        try:
            self.close()
            os.unlink(self._log.name)
        except Exception:  # noqa: BLE001
            pass

    # ------------------------------------------------------------ cases
    def request(self, req: dict) -> dict:
        """Run one request; on a hang or death the answer says so and the worker restarts next time."""
        if self.proc is None or self.proc.poll() is not None:
            self.close()
            self._start()
        self._n += 1
        req = dict(req, id=self._n)
        t0 = time.monotonic()
        try:
            self.proc.stdin.write((json.dumps(req) + "\n").encode())
            self.proc.stdin.flush()
        except BrokenPipeError:
            pass
        line = self._readline(t0 + self.timeout)
        wall = time.monotonic() - t0
        if line is not None:
            return json.loads(line)
        if not self._eof:  # no answer and the pipe still open: over the time limit
            time.sleep(0.2)  # let the faulthandler dump land
            tail = self.log_tail()
            self.close()
            return {"timed_out": True, "seconds": wall, "log": tail}
        try:
            rc = self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:  # closed its pipe but lingers
            self.proc.kill()
            rc = self.proc.wait()
        tail = self.log_tail()
        self.close()
        sig = signal.Signals(-rc).name if rc < 0 and -rc in signal.Signals._value2member_map_ else None
        return {"died": True, "returncode": rc, "signal": sig, "seconds": wall, "log": tail}

    def cli(self, argv: list[str], want_json: bool = False) -> dict:
        return self.request({"op": "cli", "argv": [str(a) for a in argv], "want_json": want_json})

    def roundtrip(self, path, out) -> dict:
        return self.request({"op": "roundtrip", "path": str(path), "out": str(out)})


# ---------------------------------------------------------------- the oracle
def judge(res: dict, *, names: str, strict_json: bool = False) -> list[tuple[str, str]]:
    """Contract violations in one command's answer, as ``(class, detail)`` pairs.

    ``names`` is the file path the error line must contain when the exit code is 2.
    The Khronos part (exit 0 on an invalid file) is :meth:`Fuzzer.khronos_verdict`.
    """
    if res.get("timed_out"):
        return [("hang", f"over {CASE_TIMEOUT:.0f} s; stack:\n{_stack(res['log'])}")]
    if res.get("died"):
        return [(f"crash:{res['signal'] or res['returncode']}", f"worker died ({res['returncode']}); log:\n{_stack(res['log'])}")]
    out = []
    exc = res.get("exc_type")
    if exc in ("MemoryError", "_ArrayMemoryError"):
        out.append(("memory", f"needs over {MEM_LIMIT >> 30} GB: {_last_line(res['exception'])}"))
    elif exc:
        out.append((f"exception:{exc}", _last_lines(res["exception"])))
    if res.get("peak_rss_mb", 0) - res.get("idle_rss_mb", 0) > MEM_LIMIT / 2**20:
        out.append(("memory", f"peak RSS {res['peak_rss_mb']:.0f} MB"))
    if res.get("seconds", 0) > CASE_TIMEOUT:
        out.append(("hang", f"took {res['seconds']:.1f} s"))
    code = res.get("code")
    text = (res.get("stdout") or "") + (res.get("stderr") or "")
    if not exc and "Traceback" in text:
        out.append(("traceback-printed", _last_lines(text)))
    if exc:
        return out
    if code not in (0, 1, 2):
        out.append((f"exit:{code}", _last_lines(res.get("stderr") or "")))
    if code == 2:
        err = (res.get("stderr") or "").rstrip("\n")
        lines = err.splitlines()
        if len(lines) != 1:
            out.append(("stderr-not-one-line", err[-800:]))
        elif not lines[0].startswith("error: "):
            out.append(("stderr-no-error-prefix", lines[0][:400]))
        elif not lines[0].startswith(f"error: {names}"):
            out.append(("stderr-no-file", lines[0][:400]))
        elif ": " not in lines[0][len(f"error: {names}: ") :]:
            out.append(("stderr-no-place", lines[0][:400]))
    if code == 0 and strict_json and res.get("stdout_json"):
        out.append(("stdout-not-strict-json", res["stdout_json"]))
    return out


def _last_line(text: str | None) -> str:
    lines = [ln for ln in (text or "").strip().splitlines() if ln.strip()]
    return lines[-1][:300] if lines else ""


def _last_lines(text: str | None, n: int = 6) -> str:
    lines = [ln for ln in (text or "").strip().splitlines() if ln.strip()]
    return "\n".join(ln[:300] for ln in lines[-n:])


def _stack(log: str, n: int = 14) -> str:
    lines = [ln for ln in (log or "").splitlines() if ln.strip() and not ln.startswith("=== case")]
    return "\n".join(ln[:200] for ln in lines[:n])


# ---------------------------------------------------------------- collection
@dataclass
class Example:
    cls: str
    command: str
    case: str  # what the mutation was
    detail: str
    output: str  # the observed stderr (or what replaced it)
    file: Path | None = None
    size: int = 0
    count: int = 1


@dataclass
class Failures:
    """Verdicts by class: the smallest example of each, and how often each class occurred."""

    save_dir: Path
    by_class: dict[tuple[str, str], Example] = field(default_factory=dict)
    cases: int = 0
    khronos_checked: int = 0
    khronos_skipped: str | None = None
    seconds: float = 0.0

    def add(self, command: str, cls: str, detail: str, output: str, case: str, file: Path | None) -> None:
        key = (command, cls)
        size = file.stat().st_size if file is not None and file.exists() else 0
        old = self.by_class.get(key)
        if old is not None:
            old.count += 1
            if not size or size >= old.size:
                return
        saved = None
        if file is not None and file.exists():
            self.save_dir.mkdir(parents=True, exist_ok=True)
            slug = "".join(c if c.isalnum() or c in "-_" else "_" for c in f"{command}__{cls}")[:90]
            saved = self.save_dir / f"{slug}{file.suffix}"
            shutil.copyfile(file, saved)
        ex = Example(cls, command, case, detail, output, saved, size, old.count if old else 1)
        self.by_class[key] = ex

    def report(self) -> str:
        head = f"{len(self.by_class)} failure classes in {self.cases} cases ({self.seconds:.1f} s); examples saved under {self.save_dir}"
        if self.khronos_skipped:
            head += f"\nKhronos check skipped: {self.khronos_skipped}"
        parts = [head]
        for (command, cls), ex in sorted(self.by_class.items(), key=lambda kv: (-kv[1].count, kv[0])):
            parts.append(f"--- [{command}] {cls}  x{ex.count}\n    case: {ex.case}\n    file: {ex.file}\n    {ex.detail.replace(chr(10), chr(10) + '    ')}")
        return "\n".join(parts)


def nan_in(obj) -> str | None:
    """Where a parsed TOML/JSON value holds a NaN (``None`` if nowhere).

    Infinity is left alone: ``inf`` as a limit reads as "no limit"; NaN is never meaningful.
    """
    stack = [("", obj)]
    while stack:
        where, v = stack.pop()
        if isinstance(v, float) and math.isnan(v):
            return where or "(top)"
        if isinstance(v, dict):
            stack.extend((f"{where}.{k}" if where else str(k), x) for k, x in v.items())
        elif isinstance(v, list):
            stack.extend((f"{where}[{i}]", x) for i, x in enumerate(v))
    return None


def toml_or_none(path: Path):
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError, RecursionError, ValueError):
        return None


# ---------------------------------------------------------------- one case end to end
class Fuzzer:
    """Writes a case to a file, runs the commands on it in the worker, judges the answers.

    GLB/glTF cases: ``inspect FILE --json`` and a load+save round trip; when either exits 0
    the Khronos validator must report no error for the file (and, for a clean file, none
    for the round trip's output).  Recipe cases: ``budget SEED --recipe FILE --json``, which
    loads and validates the whole recipe and nothing slow.
    """

    def __init__(self, work_dir: Path, save_dir: Path, recipe_glb: Path | None = None, khronos: bool = True):
        from pipeline.gltf.validator import BatchValidator, ValidatorUnavailable

        self.work = Path(work_dir)
        self.work.mkdir(parents=True, exist_ok=True)
        self.worker = Worker()
        self.save_root = Path(save_dir)
        self.failures = Failures(self.save_root)
        self.recipe_glb = recipe_glb
        self.validator = None
        if khronos:
            try:
                self.validator = BatchValidator(timeout=60)
            except ValidatorUnavailable as e:
                self.failures.khronos_skipped = str(e)
        else:
            self.failures.khronos_skipped = "disabled"
        self._t0 = time.monotonic()

    def begin(self, name: str) -> Failures:
        """Start a fresh collection (one per test), saving its examples under ``save_dir/name``."""
        skipped = self.failures.khronos_skipped
        self.failures = Failures(self.save_root / name, khronos_skipped=skipped)
        self._t0 = time.monotonic()
        return self.failures

    def close(self) -> None:
        self.worker.close()
        if self.validator is not None:
            self.validator.close()

    def _khronos(self, path: Path) -> dict | None:
        if self.validator is None:
            return None
        rep = self.validator.validate(path)
        if "error" in rep:  # the validator itself failed on this file: no verdict
            return None
        self.failures.khronos_checked += 1
        return rep

    def _add(self, command, cls, detail, res, case, file):
        output = res.get("stderr") or ("" if res.get("code") is None else f"exit {res.get('code')}")
        self.failures.add(command, cls, detail, f"exit {res.get('code')}; {output.strip()[-600:]}", case, file)

    def glb(self, data: bytes, case: str, suffix: str = ".glb") -> list[tuple[str, str]]:
        """Run one GLB/glTF case; returns the violations found (also recorded)."""
        path = self.work / f"case{suffix}"
        path.write_bytes(data)
        out_path = self.work / "roundtrip.glb"
        if out_path.exists():
            out_path.unlink()
        self.failures.cases += 1
        found = []
        answers = {"inspect": self.worker.cli(["inspect", path, "--json"], want_json=True), "roundtrip": self.worker.roundtrip(path, out_path)}
        for command, res in answers.items():
            for cls, detail in judge(res, names=str(path), strict_json=command == "inspect"):
                self._add(command, cls, detail, res, case, path)
                found.append((command, cls))
        accepted = [c for c, r in answers.items() if r.get("code") == 0]
        if accepted:
            rep = self._khronos(path)
            if rep is not None and rep["numErrors"]:
                errs = [m for m in rep["messages"] if m["severity"] == 0]
                codes = sorted({m["code"] for m in errs})
                detail = "Khronos: " + "; ".join(f"{m['code']} at {m.get('pointer', m.get('offset', ''))}: {m['message']}" for m in errs[:3])
                for command in accepted:
                    cls = f"accepted-invalid:{errs[0]['code'] if errs else codes[0]}"
                    self._add(command, cls, detail + f" (all codes: {', '.join(codes)})", answers[command], case, path)
                    found.append((command, cls))
            elif rep is not None and answers["roundtrip"].get("code") == 0 and out_path.exists():
                rep2 = self._khronos(out_path)
                if rep2 is not None and rep2["numErrors"]:
                    errs = [m for m in rep2["messages"] if m["severity"] == 0]
                    detail = "Khronos on the saved output: " + "; ".join(f"{m['code']} at {m.get('pointer', '')}: {m['message']}" for m in errs[:3])
                    self._add("roundtrip", f"output-invalid:{errs[0]['code']}", detail, answers["roundtrip"], case, path)
                    found.append(("roundtrip", f"output-invalid:{errs[0]['code']}"))
        self.failures.seconds = time.monotonic() - self._t0
        return found

    def recipe(self, data: bytes, case: str) -> list[tuple[str, str]]:
        """Run one recipe case through ``budget --recipe`` (loads and validates the recipe only)."""
        path = self.work / "case.toml"
        path.write_bytes(data)
        self.failures.cases += 1
        res = self.worker.cli(["budget", self.recipe_glb, "--recipe", path, "--json"])
        found = [("budget", cls, detail) for cls, detail in judge(res, names=str(path))]
        if res.get("code") in (0, 1):
            parsed = toml_or_none(path)
            if parsed is None:
                found.append(("budget", "accepted-invalid-toml", "tomllib rejects the file but the command accepted it"))
            else:
                where = nan_in(parsed)
                if where:
                    found.append(("budget", "accepted-nan", f"recipe value {where} is NaN and was accepted"))
        for command, cls, detail in found:
            self._add(command, cls, detail, res, case, path)
        self.failures.seconds = time.monotonic() - self._t0
        return [(c, k) for c, k, _ in found]
