"""The generic FMI co-simulation engine: it knows FMUs, connections and energy, never an application's model.

``structure`` (the system and its topology file), ``fmi`` (FMU slaves), ``algorithm`` (master
algorithms), ``observer`` (recording and energy books), ``formats`` (SSP, OSP, network FMU, JUnit),
``view`` (drawings and plots), ``execution`` (one run), ``sweep`` (many runs), ``catalog`` (named FMUs
and topologies lent by applications).
"""
