"""``cosim schema``: print the topology JSON Schema."""

from __future__ import annotations

import json

from cosim.exit_codes import EXIT_OK

__all__ = ["add_parser", "command"]


def command(args) -> int:
    """Print the schema; exit 0."""
    from cosim.engine.structure.topology import load_schema
    print(json.dumps(load_schema(), indent=2))
    return EXIT_OK


def add_parser(sub) -> None:
    """Register ``cosim schema``."""
    p = sub.add_parser("schema", help="print the topology JSON Schema",
                       description="Print the JSON Schema of topology.json (draft 2020-12), for "
                                   "editors and validators; docs/topology.md explains each key.")
    p.set_defaults(func=command)
