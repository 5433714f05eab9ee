"""The FMU scripts of the six teleoperator components (import name ``teleop_fmus``).

One pythonfmu script per FMU, named after its model identifier
(``FrictionCompensator.py``, ``TendonJoint.py``, ``TeleopController.py``,
``Environment.py``, ``Manipulator.py``, ``Operator.py``), all built on the
declarative base :mod:`teleop_fmus.wrapper`. ``cosim.teleop.builtin`` builds them
(``cosim build``); this package is installed only so that it can locate them.
"""
