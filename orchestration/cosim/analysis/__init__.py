"""Frequency-domain transparency and stability analysis of the teleoperator (``cosim analyze``).

A linear model of eq. 1-2 with the tendon joint of eq. 6 (Mahvash & Okamura
2007), read from the same topology the co-simulation runs
(:mod:`~cosim.analysis.inputs`), built with python-control
(:mod:`~cosim.analysis.model`); its two-port hybrid matrix, transmitted
impedance, transparency error, Z-width and Llewellyn's absolute-stability
criterion (:mod:`~cosim.analysis.twoport`); one analysis per topology
(:mod:`~cosim.analysis.analyze`), its files (:mod:`~cosim.analysis.report`)
and the CLI subcommand (:mod:`~cosim.analysis.command`).

This package imports control, numpy, matplotlib and fmpy (through
:mod:`cosim.topology`), never :mod:`teleop_models`.
"""

from .analyze import ENVIRONMENTS, AnalysisConfig, AnalysisResult, analyze, environment_impedance
from .command import add_analyze_parser, run_analyze
from .inputs import AnalysisInputError, TopologyModel, equilibrium_depth, load_model, model_from_system
from .model import (FrictionLevels, Impedance, TeleopParams, TerminationPick, closed_loop_growth_rate,
                    closed_loop_ss, controller_impedance, describing_function_damping,
                    hunt_crossley_linearised, pick_destabilising_terminations, step_response,
                    teleoperator_ss, with_describing_function)
from .report import write_report
from .twoport import (IDEAL_HYBRID, LlewellynResult, failure_bands, hybrid_matrix, llewellyn,
                      transmitted_impedance, transparency_error, z_width)

__all__ = ["ENVIRONMENTS", "AnalysisConfig", "AnalysisResult", "analyze", "environment_impedance",
           "add_analyze_parser", "run_analyze", "AnalysisInputError", "TopologyModel",
           "equilibrium_depth", "load_model", "model_from_system", "FrictionLevels", "Impedance",
           "TeleopParams", "TerminationPick", "closed_loop_growth_rate", "closed_loop_ss",
           "controller_impedance", "describing_function_damping", "hunt_crossley_linearised",
           "pick_destabilising_terminations", "step_response", "teleoperator_ss",
           "with_describing_function", "write_report", "IDEAL_HYBRID", "LlewellynResult",
           "failure_bands", "hybrid_matrix", "llewellyn", "transmitted_impedance",
           "transparency_error", "z_width"]
