"""What every operation shares: the step options base, the context, the result.

An op lives in ``pipeline/ops/<name>.py`` and defines

* ``NAME``: the recipe's ``op = "<name>"``;
* ``Options``: a pydantic model deriving from :class:`StepOptions` with
  ``op: Literal[NAME]`` and one documented field per option (unit and default in the
  ``description``), ``extra="forbid"`` inherited so typos are located errors;
* ``run(asset, targets, options, ctx) -> dict``: mutates ``asset`` in place for the
  selected sub-meshes (``targets``, already resolved from ``select``/``exclude``) and
  returns the step's ``metrics`` for ``report.json`` (plain JSON types only).

Ops raise :class:`OpError` for conditions the user must fix; the runner prefixes the
recipe place (``recipes/x.toml: steps[2] (decimate): ...``).  Messages start with the
op name, as glTF-Transform does (``decimate: ...``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from pydantic import BaseModel, ConfigDict, Field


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


class OpError(Exception):
    """A problem the user must fix; the message starts with the op name."""


@dataclass
class OpContext:
    """What an op may need beyond the asset: where to write images, the seed, progress."""

    # folder for the images an op writes for the report (the runner copies all of it)
    out_dir: Path | None = None
    seed: int = 0
    progress: Callable[[float, str], None] | None = None

    def report_progress(self, fraction: float, text: str = "") -> None:
        if self.progress is not None:
            self.progress(fraction, text)
