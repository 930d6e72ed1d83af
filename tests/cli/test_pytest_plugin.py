"""The pytest plugin: goldens beside the test module, obtained/diff on failure, --update-golden."""

from __future__ import annotations

import numpy as np

pytest_plugins = ["pytester"]

TEST_MODULE = '''
import numpy as np
import trimesh
from pipeline.gltf.asset import Asset, Material, Mesh, Node, Primitive


def box():
    m = trimesh.creation.box()
    prim = Primitive(attributes={"POSITION": m.vertices.astype(np.float32)}, indices=m.faces.astype(np.uint32).reshape(-1), material=0)
    a = Asset(materials=[Material(base_color_factor=(0.2, 0.5, 0.9, 1.0))], meshes=[Mesh("Box", [prim])], nodes=[Node(name="Box", mesh=0)])
    a.scenes = [{"nodes": [0]}]
    return a


def test_box(avatar_render, golden_image):
    img = avatar_render(box(), view="three_quarter", size=48, supersample=1)
    assert img.shape == (48, 48, 3)
    golden_image.check(img, "box_three_quarter")
'''


def test_golden_lifecycle(pytester):
    # The inner runs go in subprocesses: pytester's in-process runs drop the modules first
    # imported inside them, which leaves this process's GL renderer with pyrender classes
    # that later renders no longer match (shadow maps are then never made).
    pytester.makepyfile(test_avatar=TEST_MODULE)
    golden = pytester.path / "test_avatar" / "box_three_quarter.png"

    r = pytester.runpytest_subprocess("-q", "-p", "no:cacheprovider")
    r.assert_outcomes(failed=1)
    assert golden.is_file(), "a missing golden is created"
    r.stdout.fnmatch_lines(["*was missing and has been created*"])

    pytester.runpytest_subprocess("-q", "-p", "no:cacheprovider").assert_outcomes(passed=1)

    # spoil the golden: the test fails and leaves obtained + diff beside it
    from pipeline.texture.images import read_rgba, write_rgba

    good = read_rgba(golden)
    bad = good.copy()
    bad[:24, :24, :3] = 1.0
    write_rgba(golden, bad)
    r = pytester.runpytest_subprocess("-q", "-p", "no:cacheprovider")
    r.assert_outcomes(failed=1)
    r.stdout.fnmatch_lines(["*differs from golden*--update-golden*"])
    obtained, diff = golden.with_name("box_three_quarter.obtained.png"), golden.with_name("box_three_quarter.diff.png")
    assert obtained.is_file() and diff.is_file()
    assert np.abs(read_rgba(obtained) - good).max() < 1e-6, "obtained is the fresh render"

    r = pytester.runpytest_subprocess("-q", "-p", "no:cacheprovider", "--update-golden")
    r.assert_outcomes(failed=1)
    r.stdout.fnmatch_lines(["*rewritten (--update-golden)*"])
    assert np.abs(read_rgba(golden) - good).max() < 1e-6
    assert not obtained.exists() and not diff.exists()
    pytester.runpytest_subprocess("-q", "-p", "no:cacheprovider").assert_outcomes(passed=1)


def test_plugin_is_registered_and_option_exists(pytester):
    r = pytester.runpytest("--help")
    r.stdout.fnmatch_lines(["*--update-golden*"])
