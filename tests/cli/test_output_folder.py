"""Every writing command checks its output folder before it loads or does anything.

A read-only output folder, one that is a file and one under a file are bad input: exit 2,
one ``error:`` line naming the folder, nothing written, and the input never loaded (the
loaders are replaced by ones that fail the test when called).
"""

from __future__ import annotations

import os

import numpy as np
import pytest

from pipeline.cli import main
from pipeline.gltf import io as gltf_io
from tests.builders import skinned_strip


class _Loaded(AssertionError):
    pass


def _forbid(*_a, **_k):
    raise _Loaded("the input was loaded before the output folder was checked")


@pytest.fixture()
def inputs(tmp_path, monkeypatch):
    """Tiny inputs in ``<tmp>/in``, then every loader the writing commands use is forbidden."""
    from pipeline.texture.images import write_rgba

    d = tmp_path.resolve() / "in"
    d.mkdir()
    gltf_io.save(skinned_strip(), d / "strip.glb")
    (d / "r.toml").write_text(f'input = "{d / "strip.glb"}"\n[[steps]]\nop = "weld"\n')
    img = np.full((8, 8, 4), 0.5, np.float32)
    write_rgba(d / "a.png", img)
    write_rgba(d / "b.png", img)
    monkeypatch.setattr("pipeline.gltf.io.load", _forbid)
    monkeypatch.setattr("pipeline.render.imgdiff.as_float_rgb", _forbid)
    monkeypatch.setattr("pipeline.reference.build_reference", _forbid)
    return d


# command -> argv for an output folder ``out`` (the folder the command writes into)
COMMANDS = {
    "run": lambda d, out: ["run", str(d / "r.toml"), "--out", str(out), "--no-progress"],
    "render": lambda d, out: ["render", str(d / "strip.glb"), "--out", str(out)],
    "animate": lambda d, out: ["animate", str(d / "strip.glb"), "--clip", "POINT", "--out", str(out)],
    "diff": lambda d, out: ["diff", str(d / "a.png"), str(d / "b.png"), "-o", str(out / "diff.png")],
    "make-reference": lambda d, out: ["make-reference", str(out / "ref.glb")],
    "budget": lambda d, out: ["budget", str(d / "strip.glb"), "--preset", "vrchat-pc-good", "--junit", str(out / "r.xml")],
}
# commands whose output is one file: argv for that file ``path``
FILE_COMMANDS = {
    "diff": lambda d, path: ["diff", str(d / "a.png"), str(d / "b.png"), "-o", str(path)],
    "make-reference": lambda d, path: ["make-reference", str(path)],
    "budget": lambda d, path: ["budget", str(d / "strip.glb"), "--preset", "vrchat-pc-good", "--junit", str(path)],
}


def _snapshot(root):
    return {
        str(p.relative_to(root)): (p.is_dir(), None if p.is_dir() else p.read_bytes(), p.stat().st_mode)
        for p in sorted(root.rglob("*"))
    }


def _fails(argv, root, capsys, *needles) -> str:
    before = _snapshot(root)
    code = main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2, err
    assert len(err) == 1, err
    assert err[0].startswith("error: "), err
    for n in needles:
        assert n in err[0], err
    assert _snapshot(root) == before, "something was written"
    return err[0]


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_output_folder_is_a_file(command, inputs, tmp_path, capsys):
    out = tmp_path.resolve() / "out"
    out.write_text("not a folder")
    line = _fails(COMMANDS[command](inputs, out), tmp_path, capsys, f"{out}/", "output folder is a file")
    assert line == f"error: {out}/: output folder is a file"


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_output_folder_under_a_file(command, inputs, tmp_path, capsys):
    blocker = tmp_path.resolve() / "file.txt"
    blocker.write_text("not a folder")
    out = blocker / "sub" / "out"
    _fails(COMMANDS[command](inputs, out), tmp_path, capsys, f"{out}/", "under a file", str(blocker))


@pytest.mark.skipif(os.geteuid() == 0, reason="root ignores permissions")
@pytest.mark.parametrize("command", sorted(COMMANDS))
@pytest.mark.parametrize("missing", [False, True], ids=["exists", "to-create"])
def test_output_folder_read_only(command, missing, inputs, tmp_path, capsys):
    ro = tmp_path.resolve() / "ro"
    ro.mkdir()
    out = ro / "out" if missing else ro
    ro.chmod(0o555)
    try:
        _fails(COMMANDS[command](inputs, out), tmp_path, capsys, f"{out}/", "not writable")
    finally:
        ro.chmod(0o755)


@pytest.mark.parametrize("command", sorted(FILE_COMMANDS))
def test_output_file_is_a_folder(command, inputs, tmp_path, capsys):
    out = tmp_path.resolve() / "out.glb"
    out.mkdir()
    _fails(FILE_COMMANDS[command](inputs, out), tmp_path, capsys, str(out), "output file is a folder")


def test_run_output_in_a_subfolder_that_is_a_file(inputs, tmp_path, capsys):
    out = tmp_path.resolve() / "out"
    out.mkdir()
    (out / "sub").write_text("not a folder")
    recipe = inputs / "sub.toml"
    recipe.write_text(f'input = "{inputs / "strip.glb"}"\noutput = "sub/avatar.glb"\n')
    _fails(["run", str(recipe), "--out", str(out), "--no-progress"], tmp_path, capsys, f"{out / 'sub'}/", "output folder is a file")


def test_run_recipe_out_dir_checked(inputs, tmp_path, capsys):
    """Without --out the recipe's out_dir (relative to the recipe) gets the same check."""
    (inputs / "out").write_text("not a folder")
    recipe = inputs / "od.toml"
    recipe.write_text(f'input = "{inputs / "strip.glb"}"\nout_dir = "out"\n')
    _fails(["run", str(recipe), "--no-progress"], tmp_path, capsys, f"{inputs / 'out'}/", "output folder is a file")


def test_api_run_recipe_checks_too(inputs, tmp_path):
    import pipeline
    from pipeline.errors import InputError

    out = tmp_path.resolve() / "out"
    out.write_text("x")
    with pytest.raises(InputError, match="output folder is a file"):
        pipeline.run_recipe(inputs / "r.toml", out, quiet=True, progress=False)


def test_missing_output_folder_is_not_created_by_the_check(tmp_path):
    from pipeline.files import check_output_dir, check_output_file

    out = tmp_path / "a" / "b"
    assert check_output_dir(out) == out
    assert check_output_file(out / "x.glb") == out / "x.glb"
    assert not (tmp_path / "a").exists()
