"""FMI slaves: the fmpy adapter, its hot-path calls, and the FMU description."""
