"""The reference of the built-in FMUs (``docs/fmu-reference.md``), generated from the FMUs themselves.

Each built-in FMU's ``modelDescription.xml`` gives its variables: name, causality,
variability, type, unit, start value (the default) and description. The page is
made from the built FMUs, so it cannot drift from them (a test regenerates it and
compares)::

    python -m cosim.teleop.reference > docs/fmu-reference.md
"""

from __future__ import annotations

import sys

from cosim.engine.fmi.describe import variable_rows

__all__ = ["reference_markdown"]

_INTRO = """# The built-in FMUs: variables, units, defaults

Generated from the FMUs' own `modelDescription.xml` (`python -m cosim.teleop.reference`); a test
keeps this page equal to the built FMUs.

These names are the interface users script against: variables are added, never renamed. Every
quantity is in SI units; every FMU passes `fmpy.validation.validate_fmu` with zero problems. Sign
convention: positive displacement points from the operator toward the environment; every force `f_*`
is the force that component applies at that port, positive in +x; power into a component at a port is
effort x flow, and each `E*` output integrates it (J). Equation numbers refer to Mahvash & Okamura,
IEEE T-RO 2007. A String parameter with a fixed set of values lists them at the end of its
description, `(one of: ...)`; the FMU also declares them in its `VendorAnnotations` (docs/fmus.md),
and `cosim run` refuses any other value before the FMUs start. `cosim inspect NAME` prints the same
table for one FMU.
"""


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def reference_markdown(paths: dict) -> str:
    """The page for ``{fmu name: .fmu path}`` (in the given order)."""
    from fmpy import read_model_description
    parts = [_INTRO]
    for name, path in paths.items():
        md = read_model_description(str(path))
        parts.append(f"## {name}\n\n{md.description or ''}\n")
        rows = ["| variable | causality | variability | type | unit | start | description |",
                "| --- | --- | --- | --- | --- | --- | --- |"]
        for v, causality, variability, kind, unit, start, desc in variable_rows(path):
            rows.append("| " + " | ".join(_cell(c) for c in (f"`{v}`", causality, variability, kind, unit,
                                                                  start, desc)) + " |")
        parts.append("\n".join(rows) + "\n")
    return "\n".join(parts)


def main() -> int:
    """Print the page for every built-in FMU (built when missing)."""
    from cosim.teleop import builtin
    sys.stdout.write(reference_markdown({n: builtin.fmu_path(n) for n in builtin.BUILTIN_FMUS}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
