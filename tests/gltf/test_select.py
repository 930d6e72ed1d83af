"""Sub-mesh selectors: names, globs, excludes, regexes, materials, located errors."""

import pytest

from pipeline.errors import InputError
from pipeline.gltf.select import select
from tests.builders import box_asset


def test_selection_forms():
    a = box_asset(n_boxes=3, material_name="skin")
    assert [s.name for s in select(a, ["Box1"])] == ["Box1"]
    assert [s.name for s in select(a, ["Box*"], ["Box2"])] == ["Box0", "Box1"]
    assert [s.name for s in select(a, ["re:^Box[02]$"])] == ["Box0", "Box2"]
    assert [s.name for s in select(a, ["material:skin1"])] == ["Box1"]
    assert select(a, ["Nope"], allow_empty=True) == []
    with pytest.raises(InputError, match="closest names"):
        select(a, ["Bx1"])
    with pytest.raises(InputError, match="invalid regular expression"):
        select(a, ["re:("])
