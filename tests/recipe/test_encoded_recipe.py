"""recipes/realtime_ktx2.toml is recipes/realtime.toml plus output encodings, nothing else.

It copies the default recipe's steps, budget and validation (recipes have no include), so
this test fails the moment the two drift apart: a change to the default recipe must be
made in both.
"""

from pathlib import Path

from pipeline.recipe.schema import load_recipe

RECIPES = Path(__file__).resolve().parents[2] / "recipes"


def test_ktx2_recipe_is_the_default_plus_encodings():
    base, _ = load_recipe(RECIPES / "realtime.toml")
    packed, _ = load_recipe(RECIPES / "realtime_ktx2.toml")
    assert [s.model_dump() for s in packed.steps[:-1]] == [s.model_dump() for s in base.steps]
    last = packed.steps[-1]
    assert (last.op, last.select, last.format, last.color_codec, last.quality) == ("encode_textures", ["*"], "ktx2", "uastc", 100)
    assert packed.budget.model_dump() == base.budget.model_dump()
    assert packed.validation.model_dump() == base.validation.model_dump()
    assert (packed.input, packed.seed, packed.out_dir) == (base.input, base.seed, base.out_dir) and packed.output != base.output
    assert (base.write.mesh, packed.write.mesh) == ("none", "meshopt")
