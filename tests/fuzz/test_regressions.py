"""Regression files of issue 13 (``tests/data/fuzz``, written by ``python -m tests.fuzz.regressions``).

Each file is one class of bad input the fuzz found.  The contract: ``inspect --json`` and
a load+save round trip exit 2 with exactly one line ``error: <file>: <place>: <message>``
(recipes: ``budget FILE --recipe R``), run in the fuzz worker so a crash or hang is a
failure of that file only.  A second test shows each file really is invalid: the Khronos
validator reports the error code listed for it (skipped without Node).
"""

from __future__ import annotations

import pytest

from tests.fuzz.harness import Worker, judge
from tests.fuzz.regressions import BUILT_AT_TEST_TIME, CASES, DATA
from tests.fuzz.seeds import small_seeds

GLB = sorted(n for n in CASES if not n.endswith(".toml"))
RECIPES = sorted(n for n in CASES if n.endswith(".toml"))
CHAIN_SECONDS = 5.0  # a 10,000-level chain: the old recursive walk took 3-12 s


@pytest.fixture(scope="module")
def worker():
    w = Worker()
    yield w
    w.close()


def _located(res, path) -> None:
    problems = judge(res, names=str(path))
    assert not problems, problems
    assert res["code"] == 2, f"exit {res['code']} (expected 2); stderr: {res['stderr'].strip()[-500:]}"


def test_every_case_has_its_file():
    missing = [n for n in CASES if not (DATA / n).is_file()]
    assert not missing, f"run `python -m tests.fuzz.regressions` to write {missing}"
    big = [(n, (DATA / n).stat().st_size) for n in CASES if (DATA / n).stat().st_size > 16_000]
    assert not big, big


@pytest.mark.parametrize("name", GLB)
def test_bad_glb_is_a_located_error(worker, name, tmp_path):
    path = DATA / name
    _located(worker.cli(["inspect", path, "--json"]), path)
    out = tmp_path / "out.glb"
    _located(worker.roundtrip(path, out), path)
    assert not out.exists()


@pytest.mark.parametrize("name", RECIPES)
def test_bad_recipe_is_a_located_error(worker, name, tmp_path):
    glb = tmp_path / "in.glb"
    glb.write_bytes(small_seeds()[0].data)
    path = DATA / name
    _located(worker.cli(["budget", glb, "--recipe", path, "--json"]), path)


def test_node_chain_10000_is_fast(worker, tmp_path):
    """A valid 10,000-level chain: inspected in seconds; the round trip within the fuzz limits.

    Saving goes through pygltflib's ``GLTF2.from_dict`` at about 0.7 ms per node (7 s
    here), which is the writer's cost, not a walk of the graph; see issue 18.
    """
    path = tmp_path / "node_chain_10000.glb"
    path.write_bytes(BUILT_AT_TEST_TIME["node_chain_10000.glb"][0]())
    inspected = worker.cli(["inspect", path, "--json"])
    for res in (inspected, worker.roundtrip(path, tmp_path / "out.glb")):
        assert not judge(res, names=str(path)), judge(res, names=str(path))
        assert res["code"] == 0, res
    assert inspected["seconds"] < CHAIN_SECONDS, f"inspect took {inspected['seconds']:.1f} s"


@pytest.fixture(scope="module")
def khronos():
    from pipeline.gltf.validator import BatchValidator, ValidatorUnavailable

    try:
        v = BatchValidator()
    except ValidatorUnavailable as e:
        pytest.skip(f"Khronos glTF validator unavailable: {e}")
    yield v
    v.close()


@pytest.mark.parametrize("name", [n for n in GLB if CASES[n][1]])
def test_khronos_agrees_the_file_is_invalid(khronos, name):
    rep = khronos.validate(DATA / name)
    codes = sorted({m["code"] for m in rep.get("messages", []) if m["severity"] == 0})
    assert CASES[name][1] in codes, rep
