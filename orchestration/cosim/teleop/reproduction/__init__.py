"""Reproductions of the paper's figures and claims (Mahvash & Okamura 2007) by co-simulating the FMUs.

Each module reproduces one figure or claim and exposes ``reproduce(out_dir, quick=False) -> dict``,
which ``cosim report`` calls.
"""

__all__ = []
