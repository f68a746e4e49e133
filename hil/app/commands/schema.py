"""``sma-hil schema``: the bench file's JSON Schema."""
from __future__ import annotations

from hil.app import options as o


def add_parser(sub) -> None:
    o.command(sub, "schema", main, bench=None,
              help="print the bench file's JSON Schema (for editors)")


def main(args) -> int:
    import json
    from hil.bench.schema import json_schema
    print(json.dumps(json_schema(), indent=2))
    return 0
