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

__all__ = ["EXIT_OK", "EXIT_ACTIVE", "EXIT_CLAIM_FAILED", "EXIT_BAD_INPUT", "EXIT_FAILED",
           "EXIT_INCONCLUSIVE", "EXIT_SIGINT", "EXIT_SIGTERM", "SEVERITY", "most_severe",
           "BY_COMMAND"]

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


_BAD = (2, "bad input: every problem (file, JSON path or argument, a did-you-mean) on stderr, "
           "nothing run")
_SIGNALS = ((130, "stopped by SIGINT (Ctrl-C) between two steps: every step made is in the "
                  "files, summary.json says \"status\": \"interrupted\""),
            (143, "stopped by SIGTERM (as 130)"))
_STOPPED = ((130, "stopped by SIGINT (Ctrl-C)"), (143, "stopped by SIGTERM"))
_WRITE = (3, "a file could not be written")

#: Each command's exit codes and what each means there (``cosim COMMAND --help``, docs/cli.md).
BY_COMMAND: dict[str, tuple[tuple[int, str], ...]] = {
    "run": ((0, "done (also when an FMU asked to stop: summary.json's ended_by)"), _BAD,
            (3, "the simulation failed (an FMU error, an output not finite) or a file could not "
                "be written; the rows before it are kept"), *_SIGNALS),
    "check": ((0, "every passivity entry of every topology passive"),
              (1, "a passivity entry is active"),
              (4, "a passivity entry is inconclusive (its margin's sign is within the coupling "
                  "error bound, no bond bounds it, a number of its books is not finite, or the "
                  "run is too coarse to carry a verdict) and none is active"),
              (2, "bad input: every problem (file, JSON path or argument, a did-you-mean) on "
                  "stderr, nothing run; or nothing to check (no passivity entry) without "
                  "--allow-empty"),
              (3, "a run failed"), *_SIGNALS),
    "sweep": ((0, "every point ran (whatever its verdicts: they are in sweep.csv)"), _BAD,
              (3, "a point failed or was bad input (its row says why; a rerun into the same "
                  "folder runs it again)"), *_SIGNALS),
    "build": ((0, "every built-in FMU built or up to date"), _BAD,
              (3, "a build failed (pythonfmu's output on stderr)"), *_STOPPED),
    "inspect": ((0, "printed"), _BAD, *_STOPPED),
    "graph": ((0, "written"), _BAD, _WRITE, *_STOPPED),
    "schema": ((0, "printed"),),
    "analyze": ((0, "written"), _BAD, *_STOPPED),
    "export": ((0, "written"), _BAD, _WRITE, *_STOPPED),
    "identify": ((0, "fitted and written"), _BAD, _WRITE, *_STOPPED),
    "report": ((0, "every claim holds"), (1, "a claim of the paper fails"), _BAD,
               (3, "a part crashed"), *_STOPPED),
}
