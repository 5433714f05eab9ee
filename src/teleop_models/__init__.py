"""Physics of a friction-compensated, tendon-driven teleoperator.

Mahvash & Okamura, "Friction Compensation for Enhancing Transparency of a
Teleoperator with Compliant Transmission", IEEE T-RO 23(6), 2007.

Sign convention: positive displacement points from the operator toward the
environment; every force ``f_*`` is the force the named component applies
at its port, positive in +x; power into a component = effort x flow.

This package never imports FMI code; the FMU wrappers live in ``fmus/``.
"""

__version__ = "0.1.0"
