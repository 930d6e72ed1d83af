"""Image diffs: idiff semantics, PSNR/RMSE, FLIP, region masks, heat maps, the diff CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pipeline.cli import main
from pipeline.render.imgdiff import PSNR_CAP, compare_images, diff_image, ellipse_mask, flip_map, heatmap
from pipeline.texture.images import write_rgba


@pytest.fixture()
def img(rng):
    return (rng.random((48, 64, 3)) * 255).astype(np.uint8)


def test_image_diffed_with_itself_scores_zero(img):
    r = compare_images(img, img.copy())
    assert r["flip_mean"] == 0.0 and r["rmse"] == 0.0 and r["failed_pixel_pct"] == 0.0
    assert r["psnr"] == PSNR_CAP and r["passed"] is True
    assert r["pixels"] == 48 * 64


def test_statistics_match_numpy(img, rng):
    b = np.clip(img.astype(int) + rng.integers(-6, 7, img.shape), 0, 255).astype(np.uint8)
    r = compare_images(img, b)
    d = np.abs(img / 255.0 - b / 255.0)
    assert r["rmse"] == pytest.approx(np.sqrt((d**2).mean()), rel=1e-4)
    assert r["mean_error"] == pytest.approx(d.mean(), rel=1e-4)
    assert r["psnr"] == pytest.approx(20 * np.log10(1 / np.sqrt((d**2).mean())), rel=1e-4)
    fails = (d > 0.016).any(axis=2).mean() * 100
    assert r["failed_pixel_pct"] == pytest.approx(fails, rel=1e-6)
    assert 0 < r["flip_mean"] < 0.2


def test_failpercent_and_hardfail_follow_idiff(img):
    b = img.copy()
    b[:3, :10] = 255 - b[:3, :10]  # 30 of 3072 pixels (~0.98 %) changed a lot
    assert compare_images(img, b, failpercent=1.0)["passed"] is True
    assert compare_images(img, b, failpercent=0.5)["passed"] is False
    assert compare_images(img, b, failpercent=1.0, hardfail=0.5)["passed"] is False
    # below the per-pixel threshold nothing fails
    c = np.clip(img.astype(int) + 2, 0, 255).astype(np.uint8)
    r = compare_images(img, c)
    assert r["failed_pixels"] == 0 and r["passed"]
    assert compare_images(img, c, fail=0.001)["passed"] is False
    assert compare_images(img, b, failpercent=5, flip_max=1e-6)["passed"] is False


def test_region_scores_see_a_small_change_the_whole_image_forgives(img):
    b = img.copy()
    b[10:14, 10:16] = 0  # 24 pixels: under 1 % of the image
    mask = np.zeros(img.shape[:2], bool)
    mask[5:20, 5:25] = True  # 300 pixels: 8 % of the region changed
    whole = compare_images(img, b)
    region = compare_images(img, b, mask=mask)
    assert whole["passed"] and not region["passed"]
    assert region["pixels"] == 300 and region["failed_pixels"] == whole["failed_pixels"]
    d = np.abs(img / 255.0 - b / 255.0)[mask]
    assert region["rmse"] == pytest.approx(np.sqrt((d**2).mean()), rel=1e-4)
    fm = flip_map(img, b)
    assert region["flip_mean"] == pytest.approx(float(fm[mask].mean()), rel=1e-5)
    elsewhere = ~mask
    elsewhere[8:16, 8:18] = False
    assert compare_images(img, b, mask=elsewhere)["failed_pixels"] == 0
    empty = compare_images(img, b, mask=np.zeros_like(mask))
    assert empty["pixels"] == 0 and empty["passed"]


def test_size_mismatch_is_refused(img):
    with pytest.raises(ValueError, match="differ in size"):
        compare_images(img, img[:-1])


def test_heatmap_ramp_and_outlines(img):
    h = heatmap(np.array([[0.0, 0.5, 1.0]]))
    assert h.shape == (1, 3, 3) and h.dtype == np.uint8
    assert h[0, 0].sum() < h[0, 1].sum() < h[0, 2].sum(), "brighter means larger error"
    mask = ellipse_mask(48, (20, 20), 8, 5)
    assert mask.sum() == pytest.approx(np.pi * 8 * 5, rel=0.1)
    d = diff_image(img, img)
    assert d.shape == img.shape and d.max() < 10, "identical images give a black heat map"
    m = np.zeros(img.shape[:2], bool)
    m[10:30, 10:30] = True
    outlined = diff_image(img, img, masks={"eyes": m})
    assert (outlined[10, 10:30] == (0, 220, 255)).all() and outlined[20, 20].max() < 10


def test_diff_cli_json_exit_codes_and_heatmap(tmp_path, img, capsys):
    a, b, bad = tmp_path / "a.png", tmp_path / "b.png", tmp_path / "c.png"
    write_rgba(a, img)
    write_rgba(b, img)
    changed = img.copy()
    changed[:20] = 0
    write_rgba(bad, changed)
    assert main(["diff", str(a), str(b), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert {"flip_mean", "psnr", "rmse", "failed_pixel_pct", "passed"} <= set(doc)
    assert doc["passed"] and doc["flip_mean"] == 0
    out = tmp_path / "d.png"
    assert main(["diff", str(a), str(bad), "-o", str(out)]) == 1
    assert "FAIL" in capsys.readouterr().out and out.is_file()
    assert main(["diff", str(a), str(bad), "--failpercent", "50", "--json"]) == 0
    capsys.readouterr()
    assert main(["diff", str(a), str(bad), "--failpercent", "50", "--flip-max", "0.01"]) == 1
    capsys.readouterr()
    assert main(["diff", str(a), str(tmp_path / "missing.png")]) == 2
    assert "missing.png" in capsys.readouterr().err
