"""The exceptions of stagger: the command line's messages, with the code, step and t of stagger::Error."""


class Error(RuntimeError):
    """A run refused or failed. str(e) is the command line's message (after 'coordinator: '), e.g.
    'bad.pbtxt:3:13: constraints[0].distance.a.body: unknown body 'bib''.

    code: the ErrorCode's name ('bad_scene', 'handshake', 'solver_failed', ...); step and t: where a run
    failed (step -1 before the first step)."""

    def __init__(self, message, code="unspecified", step=-1, t=0.0):
        super().__init__(message)
        self.code = code
        self.step = step
        self.t = t


class SceneError(Error, ValueError):
    """Bad input before anything runs: a scene that does not load, a setting out of range (the command
    line's exit status 2)."""


class RunError(Error):
    """A run that started and did not finish (the command line's exit status 1): result holds what it
    wrote (every committed step) and result.status the reason."""

    def __init__(self, message, result=None, code="run_failed", step=-1, t=0.0):
        super().__init__(message, code, step, t)
        self.result = result


class NonConvergedWarning(UserWarning):
    """A run that finished with steps whose passes did not converge (status 'ok_with_warnings: ...')."""


def from_code(message, code, step, t):
    """The exception for a stagger::Error (called by _stagger)."""
    cls = SceneError if code == "bad_scene" else Error
    return cls(message, code, step, t)
