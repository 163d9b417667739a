"""The one error type for mistakes a user can make (bad files, bad values)."""

from __future__ import annotations

from collections.abc import Sequence


class ShadingRigError(ValueError):
    """A problem with the user's input, with a message that says what to do.

    The command line prints ``str(error)`` on one line and exits with code 2;
    nothing that raises it should need a traceback to be understood.
    """


class ProblemsError(ShadingRigError):
    """Every problem found in one file, each prefixed with its JSON path, in one message.

    ``source`` is the file; ``problems`` the list. One problem reads ``"<file>: <problem>"``,
    several ``"<file>: N problems: <p1>; <p2>; ..."``.
    """

    def __init__(self, source: str, problems: Sequence[str]):
        self.source = source
        self.problems = list(problems)
        head = f"{source}: " if source else ""
        if len(self.problems) == 1:
            msg = f"{head}{self.problems[0]}"
        else:
            msg = f"{head}{len(self.problems)} problems: " + "; ".join(self.problems)
        super().__init__(msg)


class RigError(ProblemsError):
    """A rig file or rig value that breaks the schema or MODEL.md.

    ``problems`` lists every problem found, each prefixed with its JSON path
    (``"edits[2].keys[0].size must be in (0, 1], got 0"``).
    """


def why_not_a_file(path, kind: str) -> str:
    """Why ``path`` cannot be read as a ``kind`` file, for a message: ``"is a folder, not a <kind>"``,
    ``"is a symbolic link that leads nowhere (a loop, or to a missing file)"`` or ``"does not exist"``."""
    import os

    p = os.fspath(path)
    if os.path.isdir(p):
        return f"is a folder, not {kind}"
    if os.path.islink(p):
        return "is a symbolic link that leads nowhere (a loop, or to a missing file)"
    if os.path.exists(p):
        return f"is not a regular file (a device or a pipe), not {kind}"
    return "does not exist"
