"""The exit codes of every ``cosim`` command: the one table (the README documents it).

====  ==========================================================================
code  meaning
====  ==========================================================================
0     done; for ``check``: every passivity entry passive
1     ``check``: a passivity entry is active; ``report``: a paper claim fails
2     bad input (file, JSON path or argument named on stderr); for ``check`` also a
      topology with nothing to check (no passivity entry) unless ``--allow-empty``
3     a simulation or an FMU build failed, or a file could not be written (partial
      results kept)
4     ``check``: a passivity entry is inconclusive (its margin's sign is within
      the coupling error bound, or no bond bounds it) and none is active
130   stopped by SIGINT (Ctrl-C): the files hold every step made, summary.json
      says ``"status": "interrupted"``
143   stopped by SIGTERM (as 130)
====  ==========================================================================
"""

EXIT_OK = 0
EXIT_ACTIVE = 1
EXIT_CLAIM_FAILED = 1
EXIT_BAD_INPUT = 2
EXIT_FAILED = 3
EXIT_INCONCLUSIVE = 4
EXIT_SIGINT = 130       # 128 + SIGINT
EXIT_SIGTERM = 143      # 128 + SIGTERM

#: With several outcomes (``cosim check A B``) the most severe code wins, in this order:
#: interrupted > bad input > a failed run > active > inconclusive > ok.
SEVERITY = {EXIT_SIGTERM: 6, EXIT_SIGINT: 5, EXIT_BAD_INPUT: 4, EXIT_FAILED: 3, EXIT_ACTIVE: 2,
            EXIT_INCONCLUSIVE: 1, EXIT_OK: 0}


def most_severe(codes) -> int:
    """The most severe of several exit codes (:data:`SEVERITY`); 0 for none."""
    return max(codes, key=SEVERITY.__getitem__, default=EXIT_OK)
