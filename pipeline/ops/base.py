"""What every operation shares: the step options base, the context, the result.

An op lives in ``pipeline/ops/<name>.py`` and defines

* ``NAME``: the recipe's ``op = "<name>"``;
* ``Options``: a pydantic model deriving from :class:`StepOptions` with
  ``op: Literal[NAME]`` and one documented field per option (unit and default in the
  ``description``), ``extra="forbid"`` inherited so typos are located errors;
* ``run(asset, targets, options, ctx) -> dict``: mutates ``asset`` in place for the
  selected sub-meshes (``targets``, already resolved from ``select``/``exclude``) and
  returns the step's ``metrics`` for ``report.json`` (plain JSON types only); a
  ``warnings`` list in them goes to the report's warnings too (never drop data silently).

Ops raise :class:`OpError` for conditions the user must fix; the runner prefixes the
recipe place (``recipes/x.toml: steps[2] (decimate): ...``).  Messages start with the
op name, as glTF-Transform does (``decimate: ...``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from pydantic import BaseModel, ConfigDict, Field

from pipeline.gltf.asset import SubMesh
from pipeline.gltf.select import names_match
from pipeline.render.coverage import COVERAGE_SIZE  # pyrender itself is imported only when rendering


class StepOptions(BaseModel):
    """Fields every step has: which sub-meshes it acts on."""

    model_config = ConfigDict(extra="forbid")

    op: str
    select: list[str] = Field(
        default_factory=lambda: ["*"],
        description="Sub-mesh selectors: globs on node path or mesh name, `re:<regex>`, `material:<glob>`. Default: all.",
    )
    exclude: list[str] = Field(default_factory=list, description="Selectors removed from the selection.")
    allow_empty: bool = Field(False, description="Allow a selection that matches nothing (otherwise an error).")
    name: str | None = Field(None, description="Label for the report (defaults to the op name).")


class Salience(BaseModel):
    """Options of ops that spend a budget where a viewer looks (``fit_budget``, ``merge``).

    One definition, so the recipe's importance table means the same in every op that
    reads it.
    """

    importance: dict[str, float] = Field(
        default_factory=dict,
        description="Selector (glob or `re:` on mesh name or node path, or `role:`) -> importance weight; the first matching entry wins. Default 1 for unmatched parts.",
    )
    default_importance: float = Field(1.0, gt=0, description="Importance of parts no `importance` entry matches. Default 1.")
    coverage_size: int = Field(COVERAGE_SIZE, ge=32, le=2048, description="Resolution of the coverage renders in pixels. Default 256.")

    def importance_of(self, sm: SubMesh, role: str | None) -> float:
        """The first matching ``importance`` entry's weight, else ``default_importance``."""
        for pattern, w in self.importance.items():
            if names_match([sm.name, sm.node_path], pattern, role):
                return float(w)
        return self.default_importance


class OpError(Exception):
    """A problem the user must fix; the message starts with the op name."""


@dataclass
class OpContext:
    """What an op may need beyond the asset: where to write images, the seed, progress."""

    # folder for the images an op writes for the report (the runner copies all of it)
    out_dir: Path | None = None
    seed: int = 0
    # texture memory of the recipe's input (stats' texture_bytes): the default texture budget
    source_texture_bytes: int | None = None
    # the recipe's validation views and poses (and its bone map), where ops that weight
    # parts by coverage look by default
    views: list[str] | None = None
    poses: list[str] | None = None
    bone_map: dict[str, str] | None = None
    # pixels on a side at which validation renders before filtering down (size x supersample)
    view_size: int | None = None
    progress: Callable[[float, str], None] | None = None

    def report_progress(self, fraction: float, text: str = "") -> None:
        if self.progress is not None:
            self.progress(fraction, text)
