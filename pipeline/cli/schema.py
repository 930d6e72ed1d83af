"""``avatar-pipeline schema``: print the recipe JSON Schema.

The schema is :func:`pipeline.recipe.schema.json_schema`, built from every op's options
model; it is imported when the command runs (pydantic and the ops are not needed at
start-up).
"""

from __future__ import annotations

import json


def register(sub) -> None:
    p = sub.add_parser("schema", help="Print the recipe JSON Schema.")
    p.set_defaults(func=cmd_schema)


def cmd_schema(args) -> int:
    from pipeline.recipe.schema import json_schema  # lazy: pydantic and the ops

    print(json.dumps(json_schema(), indent=2))
    return 0
