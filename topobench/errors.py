"""Error types whose messages are meant to be shown to a user on one line.

Every error the CLI reports as ``topobench: error: <message>`` (exit status 2)
derives from :class:`TopobenchError`; anything else is a bug and keeps its
traceback.
"""


def one_line(exc: BaseException) -> str:
    """``Type: message at file:line`` on one line, for reporting a plugin's exception."""
    import traceback

    tb = traceback.extract_tb(exc.__traceback__)
    where = f" at {tb[-1].filename.rsplit('/', 1)[-1]}:{tb[-1].lineno}" if tb else ""
    return f"{type(exc).__name__}: {exc}{where}".replace("\n", " ")


def clip(value: object, limit: int = 60) -> str:
    """``repr(value)`` cut to ``limit`` characters, for echoing hostile input in a message."""
    text = repr(value)
    return text if len(text) <= limit else f"{text[:limit - 12]}... ({len(text)} chars)"


class TopobenchError(Exception):
    """A user-facing error: the message names the problem in one line."""


class WorldError(TopobenchError):
    """A world file or world specification is malformed or inconsistent."""


class InvalidActionError(TopobenchError):
    """A strategy chose an action that is not a port offset of the current vertex."""


class LogError(TopobenchError):
    """An observation log is malformed or inconsistent with itself."""


class OptionError(TopobenchError):
    """An unknown entry name, option key or out-of-range option value."""


class TreeTooLargeError(TopobenchError):
    """An unpruned manager would hold more hypotheses than its cap allows."""


class InfrastructureError(TopobenchError):
    """A failure of the machinery around a trial, not of the entry it runs: a
    preload or sandbox that cannot start, a worker lost, a plugin missing or
    different on a worker, the scheduler gone, a full disk.

    Never stored as a trial's result.  ``kind`` names the failure class (one of
    :data:`INFRASTRUCTURE_KINDS`), so ``compete`` can retry a bounded number of
    times and then report one line per kind with a non-zero exit status.
    """

    def __init__(self, kind: str, message: str) -> None:
        super().__init__(message)
        self.kind = kind

    def __reduce__(self) -> tuple[type, tuple[str, str]]:
        # raised on a Dask worker and pickled back to the client: keep both arguments
        return (type(self), (self.kind, str(self)))


#: the failure classes an :class:`InfrastructureError` may carry
INFRASTRUCTURE_KINDS = ("preload", "sandbox", "worker-lost", "plugin-mismatch", "scheduler-lost", "disk-full")


class TrialFault(TopobenchError):
    """A contestant's fault seen by the referee (a plugin's exception reported
    over the wire, a timeout, a malformed reply, a dead contestant): the
    trial's result gets ``status`` and this message as its reason."""

    def __init__(self, status: str, message: str) -> None:
        super().__init__(message)
        self.status = status


class InfrastructureFailures(TopobenchError):
    """Trials that could not be run after their retries, for reasons outside them.

    Raised once a run has stored every result it could, so nothing is lost and a
    rerun resumes with exactly the trials listed here.  The CLI prints one line
    per kind (:meth:`lines`) and exits with status 3.
    """

    def __init__(self, failures: "list[InfrastructureError]", not_started: int = 0, streak: int = 0) -> None:
        self.failures = failures
        #: trials never attempted: the run stopped early after ``streak`` such failures in a row
        self.not_started = not_started
        self.streak = streak
        super().__init__("; ".join(self.lines()))

    def lines(self) -> list[str]:
        by_kind: dict[str, list[InfrastructureError]] = {}
        for f in self.failures:
            by_kind.setdefault(f.kind, []).append(f)
        out = [f"{kind}: {len(fs)} trial(s) not run (not stored; rerun to resume): {fs[0]}"
               for kind, fs in sorted(by_kind.items())]
        if self.not_started:
            out.append(f"stopped early: {self.streak} trials in a row could not be run, so "
                       f"{self.not_started} more trial(s) were not started (rerun to resume)")
        return out
