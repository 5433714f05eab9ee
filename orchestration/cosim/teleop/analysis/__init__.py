"""Frequency-domain transparency and stability analysis of the teleoperator (``cosim analyze``).

A linear model of eq. 1-2 with the tendon joint of eq. 6 (Mahvash & Okamura
2007), read from the same topology the co-simulation runs
(:mod:`~cosim.teleop.analysis.inputs`), built with python-control
(:mod:`~cosim.teleop.analysis.model`); its two-port hybrid matrix, transmitted
impedance, transparency error, Z-width and Llewellyn's absolute-stability
criterion (:mod:`~cosim.teleop.analysis.twoport`); one analysis per topology
(:mod:`~cosim.teleop.analysis.analyze`), and its files (:mod:`~cosim.teleop.analysis.report`); the
command is :mod:`cosim.cli.analyze`.

Import from the submodules; the package itself imports nothing (python-control is heavy).
"""

