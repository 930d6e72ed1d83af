"""The main job's output in the real client: three.js r187 in headless Chromium (issue 15 item 5).

One Chromium for the module; the output comes from the session's one run of the main job
(``main_job`` in tests/conftest.py).  Skips, naming what is missing, without Chromium, node
or the npm packages (``.ci/run`` installs them); ``-m 'not client'`` deselects.
"""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from pipeline.gltf import io as gltf_io
from pipeline.gltf.stats import totals

OUTPUT = "reference_realtime.glb"



@pytest.fixture(scope="module")
def loaded(browser, main_job):
    """The output loaded and drawn once in a fresh harness tab; (load info, report, out dir)."""
    _, report, out_dir = main_job
    browser.open_harness(384, 384)
    info = browser.call("load", name="out", url=browser.serve(out_dir / OUTPUT))
    return info, report, out_dir


def _two_pass(asset) -> tuple[int, int]:
    """(primitives, triangles) three.js draws twice: BLEND and double-sided (back faces, then front)."""
    prims = tris = 0
    for sm in asset.submeshes():
        prim = asset.primitive(sm)
        mat = asset.materials[prim.material] if prim.material is not None else None
        if mat is not None and mat.alpha_mode == "BLEND" and mat.double_sided:
            prims += 1
            tris += prim.triangle_count
    return prims, tris


@pytest.mark.client
def test_output_loads_without_errors_or_warnings(loaded, browser):
    info, _, _ = loaded
    assert info["triangles"] > 0 and info["meshes"] > 0
    assert browser.problems() == []


@pytest.mark.client
def test_triangles_and_calls_match_inspect(loaded):
    """What three.js draws is what inspect counts, plus the second pass of double-sided BLEND."""
    info, _, out_dir = loaded
    asset = gltf_io.load(out_dir / OUTPUT)
    t = totals(asset)
    prims, tris = _two_pass(asset)
    assert (info["triangles"], info["calls"]) == (t["triangles"] + tris, t["draw_calls"] + prims)


@pytest.mark.client
def test_draw_calls_within_the_recipe_budget(loaded):
    info, report, _ = loaded
    limit = next(r["limit"] for r in report["budget"] if r["metric"] == "draw_calls" and not r["part"])
    assert info["calls"] <= limit


@pytest.mark.client
def test_skinned_animation_runs(loaded, browser):
    """Arm, spine and neck bones turned: skinned pixels move in the client's own skinning."""
    r = browser.call("poseDiff", name="out", t=1.0)
    assert r["bones"] >= 6
    assert r["changed_px"] > 0.15 * r["covered_px"] > 0


def _covered(img: np.ndarray) -> float:
    """Fraction of pixels that differ from the viewer's clear colour (0xe8ebef)."""
    bg = np.array([0xE8, 0xEB, 0xEF])
    return float((np.abs(img[..., :3].astype(int) - bg).sum(-1) > 30).mean())


@pytest.mark.client
def test_report_viewer_draws_both_models(browser, main_job, tmp_path):
    """report.html opened from file:// (offline): the viewer's two halves each show an avatar."""
    _, _, out_dir = main_job
    page = out_dir / "report.html"
    assert "three.js 0.187.0" in page.read_text(encoding="utf-8")
    browser.open(page.as_uri(), width=1000, height=640, ready="viewerReady")
    rect = browser.evaluate("(() => { const c = document.querySelector('#ap-viewer canvas'); c.scrollIntoView();"
                            " const r = c.getBoundingClientRect(); return [r.left, r.top, r.width, r.height]; })()")
    drawn = browser.evaluate("window.viewerInfo")
    shot = np.asarray(Image.open(browser.screenshot(tmp_path / "viewer.png")).convert("RGB"))
    x, y, w, h = (int(round(v)) for v in rect)
    canvas = shot[y : y + h, x : x + w]
    left, right = _covered(canvas[:, : w // 2]), _covered(canvas[:, w // 2 :])
    assert [d["triangles"] > 0 for d in drawn] == [True, True]
    assert left > 0.05 and right > 0.05, (left, right)
    assert abs(left - right) < 0.5 * max(left, right)  # the same avatar, framed by one camera
    assert browser.problems() == []


def test_viewer_unavailable_says_why(monkeypatch, tmp_path):
    """Without three.js the report says the viewer is unavailable and why (never a silent blank)."""
    from pipeline.client.viewer import viewer_section

    monkeypatch.setenv("AVATAR_PIPELINE_THREEJS", str(tmp_path / "none"))
    html, why = viewer_section(tmp_path / "a.glb", tmp_path / "b.glb")
    assert why and "three.js not found" in why and "npm install" in why
    assert "viewer unavailable" in html and "three.js not found" in html
