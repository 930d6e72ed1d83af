"""Property-based fuzz of bad input (issue 13): GLB bytes, single JSON edits, corrupt recipes.

The property, for every generated case (see :func:`tests.fuzz.harness.judge`): exit 0, 1
or 2; nothing escapes (no traceback, no ``MemoryError``/``RecursionError``); under 20 s
and 2 GB per command; exit 2 prints exactly one line ``error: <file>: <place>: <msg>``;
``inspect --json`` prints strict JSON; and a GLB the tool accepts (exit 0) has no
Khronos validator error (the Khronos part is skipped without Node).

Each case runs in a persistent worker subprocess (a segfault or hang is a failure, not a
dead pytest).  Hypothesis generates the cases from a fixed seed with a bounded count;
failures are collected by class instead of raised, so one run lists every class with
its smallest example (saved under ``--fuzz-save`` or pytest's basetemp) rather than
stopping, and shrinking, at the first.

CI mode (default): 1,200 cases, ~45 s for this module on two cores.  ``--fuzz-long`` runs
``--fuzz-cases`` (10,000) over the built seeds and the big avatars.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import HealthCheck, Phase, given, seed, settings

from tests.fuzz.harness import Fuzzer, Worker, judge
from tests.fuzz.seeds import large_seeds, small_seeds
from tests.fuzz.strategies import byte_cases, json_edit_cases, recipe_cases, recipe_seeds

# CI case counts per test (~30 s of cases on two cores): ~30 ms a byte case, ~20 ms a JSON edit or a recipe
CI_CASES = {"bytes": 350, "json": 600, "recipes": 250}
# shares of --fuzz-cases in the long run
LONG_SHARES = {"bytes": 0.35, "json": 0.5, "recipes": 0.15}


@pytest.fixture(scope="module")
def fuzzer(request, tmp_path_factory):
    save = request.config.getoption("--fuzz-save")
    save = Path(save) if save else tmp_path_factory.getbasetemp() / "fuzz-failures"
    work = tmp_path_factory.mktemp("fuzz-work")
    glb = work / "recipe_input.glb"
    glb.write_bytes(small_seeds()[0].data)
    f = Fuzzer(work, save, recipe_glb=glb)
    yield f
    f.close()


def _run(fuzzer: Fuzzer, request, name: str, strategy, n: int, run_one) -> None:
    failures = fuzzer.begin(name)

    @settings(
        max_examples=n,
        deadline=None,
        database=None,
        phases=[Phase.generate],
        suppress_health_check=list(HealthCheck),
        report_multiple_bugs=False,
    )
    @given(case=strategy)
    def prop(case):
        run_one(case)

    seed(request.config.getoption("--fuzz-seed"))(prop)()
    report = failures.report()
    failures.save_dir.mkdir(parents=True, exist_ok=True)
    (failures.save_dir / "report.txt").write_text(report + "\n")
    print(f"\n[fuzz {name}] {failures.cases} cases in {failures.seconds:.1f} s, Khronos checked {failures.khronos_checked}, worker starts {fuzzer.worker.starts}")
    if failures.by_class:
        pytest.fail(report, pytrace=False)


def _glb(fuzzer):
    return lambda case: fuzzer.glb(case.data, f"{case.seed}: {case.what}", case.suffix)


def _recipe(fuzzer):
    return lambda case: fuzzer.recipe(case.data, f"{case.seed}: {case.what}")


# ---------------------------------------------------------------- the harness itself
def test_seeds_are_valid(fuzzer):
    """Every seed loads, inspects and round-trips (exit 0), and the Khronos validator finds no error."""
    fuzzer.begin("seeds")
    for s in small_seeds():
        assert fuzzer.glb(s.data, f"{s.name}: unmodified") == [], fuzzer.failures.report()
    if fuzzer.validator is not None:
        assert fuzzer.failures.khronos_checked >= 2 * len(small_seeds())


def test_harness_catches_crash_hang_and_memory():
    """A segfault, a hang and an allocation over the limit are failures of their class; the worker restarts each time."""
    w = Worker(timeout=2.0)
    try:
        for what, expect in (("segfault", "crash:SIGSEGV"), ("hang", "hang"), ("memory", "memory"), ("exit0", None)):
            res = w.request({"op": "selftest", "what": what})
            assert [c for c, _ in judge(res, names="x")] == ([expect] if expect else []), (what, res)
        assert w.cli(["schema"])["code"] == 0
        assert w.starts == 3  # first start, then after the segfault and the hang (a MemoryError leaves it alive)
        assert w.hello["rlimit_as"] > w.hello["idle"]["VmSize"]
    finally:
        w.close()


# ---------------------------------------------------------------- CI mode
def test_fuzz_glb_bytes(fuzzer, request):
    """Truncations and byte flips in the header, JSON chunk, BIN chunk and embedded PNGs."""
    _run(fuzzer, request, "glb_bytes", byte_cases(small_seeds()), CI_CASES["bytes"], _glb(fuzzer))


def test_fuzz_json_edits(fuzzer, request):
    """Single edits of the glTF document (random paths and the classes of issue 13), as .glb and .gltf."""
    _run(fuzzer, request, "json_edits", json_edit_cases(small_seeds()), CI_CASES["json"], _glb(fuzzer))


def test_fuzz_recipes(fuzzer, request):
    """Corrupt recipes through ``budget FILE --recipe R`` (loads and validates the whole recipe)."""
    _run(fuzzer, request, "recipes", recipe_cases(recipe_seeds()), CI_CASES["recipes"], _recipe(fuzzer))


# ---------------------------------------------------------------- long mode
@pytest.mark.fuzz_long
@pytest.mark.parametrize("kind", sorted(LONG_SHARES))
def test_fuzz_long(fuzzer, request, kind):
    """``--fuzz-long``: thousands of cases; the big avatars join the built seeds (1 case in ~15)."""
    n = max(1, round(request.config.getoption("--fuzz-cases") * LONG_SHARES[kind]))
    small, large = small_seeds(), large_seeds()
    seeds = small[:3] + large[:1] + small[3:] + small + large[1:]  # Hypothesis favours early entries: spread the big ones
    if kind == "bytes":
        _run(fuzzer, request, "long_glb_bytes", byte_cases(seeds), n, _glb(fuzzer))
    elif kind == "json":
        _run(fuzzer, request, "long_json_edits", json_edit_cases(seeds), n, _glb(fuzzer))
    else:
        _run(fuzzer, request, "long_recipes", recipe_cases(recipe_seeds()), n, _recipe(fuzzer))
