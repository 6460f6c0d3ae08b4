"""The error every command turns into one line and exit status 2.

:class:`UsageError` is bad input that is not a scenario key (an output path,
a command-line option); a scenario's own errors are
:class:`formation_mj.scenario.ScenarioError`. Both are caught by
:func:`formation_mj.cli.main`, printed as ``formation-mj: error: <message>``
and end the process with status 2, before anything is written.
"""

from __future__ import annotations


class UsageError(Exception):
    """Bad input to a command: the message names the path or option and the problem."""
