"""JUnit XML reports of ``cosim check`` (one test case per passivity entry).

The layout is the common JUnit schema that CI systems read (GitHub Actions,
GitLab, Jenkins): ``<testsuites>`` with one ``<testsuite>`` per topology and
one ``<testcase>`` per passivity entry. An ``active`` verdict is a
``<failure type="PassivityViolation">``, an ``inconclusive`` one a
``<failure type="PassivityInconclusive">`` (CI must not count it as a pass);
a topology that could not be loaded, or whose run failed, gives ``<error>``
test cases. Each passivity test case carries the ``verdict``, ``min_margin``
(J), ``t_min`` (s), ``e0`` (J), ``residual_bound`` (J: the coupling error
bound; ``None`` when no bond bounds it), ``margin_lower`` / ``margin_upper``
(J), ``dominant_bond`` and the base ``step`` (s) as properties.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

__all__ = ["Case", "Suite", "to_xml", "write_junit"]


@dataclass
class Case:
    """One test case.

    ``failure`` / ``error``: message when it failed / could not run (else None).
    ``failure_type``: the ``type`` of the ``<failure>`` element.
    ``skipped``: message when nothing was checked and that was allowed (``--allow-empty``).
    ``properties``: name -> value, written as ``<property>`` elements.
    """

    name: str
    classname: str
    time: float = 0.0
    failure: str | None = None
    error: str | None = None
    details: str = ""
    properties: dict[str, object] = field(default_factory=dict)
    failure_type: str = "PassivityViolation"
    skipped: str | None = None


@dataclass
class Suite:
    """The test cases of one topology."""

    name: str
    cases: list[Case] = field(default_factory=list)
    time: float = 0.0


def _case(parent: ET.Element, case: Case) -> None:
    el = ET.SubElement(parent, "testcase", name=case.name, classname=case.classname,
                       time=f"{case.time:.6f}")
    if case.properties:
        props = ET.SubElement(el, "properties")
        for key, value in case.properties.items():
            ET.SubElement(props, "property", name=key, value="null" if value is None else str(value))
    if case.failure is not None:
        ET.SubElement(el, "failure", message=case.failure, type=case.failure_type).text = \
            case.details or case.failure
    if case.error is not None:
        ET.SubElement(el, "error", message=case.error.splitlines()[0] if case.error else "",
                      type="CosimError").text = case.details or case.error
    if case.skipped is not None:
        ET.SubElement(el, "skipped", message=case.skipped)
    if case.details and case.failure is None and case.error is None:
        ET.SubElement(el, "system-out").text = case.details


def to_xml(suites: Sequence[Suite]) -> str:
    """The JUnit XML text of ``suites``."""
    root = ET.Element("testsuites", name="cosim check")
    totals = {"tests": 0, "failures": 0, "errors": 0, "skipped": 0}
    for suite in suites:
        counts = {"tests": len(suite.cases),
                  "failures": sum(c.failure is not None for c in suite.cases),
                  "errors": sum(c.error is not None for c in suite.cases),
                  "skipped": sum(c.skipped is not None for c in suite.cases)}
        for k in totals:
            totals[k] += counts[k]
        el = ET.SubElement(root, "testsuite", name=suite.name, time=f"{suite.time:.6f}",
                           **{k: str(v) for k, v in counts.items()})
        for case in suite.cases:
            _case(el, case)
    for k, v in totals.items():
        root.set(k, str(v))
    ET.indent(root)
    text = ET.tostring(root, encoding="unicode")
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + _NOT_XML.sub(_escape, text) + "\n"


#: Characters XML 1.0 cannot hold even escaped (a NUL in a topology's name, an FMU message).
_NOT_XML = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f\ud800-\udfff\ufffe\uffff]")


def _escape(match: re.Match) -> str:
    return f"\\x{ord(match.group()):02x}" if ord(match.group()) < 256 else f"\\u{ord(match.group()):04x}"


def write_junit(path: str | Path, suites: Sequence[Suite]) -> Path:
    """Write :func:`to_xml` to ``path`` (parent folders created)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(to_xml(suites), encoding="utf-8")
    return path
