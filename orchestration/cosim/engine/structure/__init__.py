"""The system structure: resolved System dataclasses, the topology.json loader and schema, e0 expressions."""
