"""The one base of every error shovelsim reports: a one-line message that names the file, key or FMU
(the CLI prints it and exits 1); the cause stays attached (``raise ... from err``) for a traceback."""


class ShovelsimError(Exception):
    """An input, build, FMU or run that cannot go on, said in one line."""


class Terminated(KeyboardInterrupt):
    """SIGTERM (or SIGHUP) raised in the main thread as Ctrl-C is, so that the one shutdown path (cleanup in
    ``finally`` blocks, children ended, what was kept said) serves both; ``signal`` is the signal's number."""

    def __init__(self, signal: int):
        super().__init__(signal)
        self.signal = signal


_RECEIVED: list[int] = []  # the signals raise_on_termination's handlers raised, in order


def raise_on_termination() -> None:
    """From now on SIGTERM and SIGHUP raise Terminated in the main thread, SIGINT KeyboardInterrupt, and each is
    remembered: one whose exception Python ignored (raised inside a __del__ or a weakref callback, where exceptions
    are only printed) is raised again at the next check_interrupted()."""
    import signal as signals

    def handler(number, frame):
        _RECEIVED.append(number)
        raise Terminated(number)

    def interrupt(number, frame):
        _RECEIVED.append(number)
        raise KeyboardInterrupt
    for number in (signals.SIGTERM, signals.SIGHUP):
        signals.signal(number, handler)
    if signals.getsignal(signals.SIGINT) is signals.default_int_handler:  # not where Ctrl-C is ignored
        signals.signal(signals.SIGINT, interrupt)


def check_interrupted() -> None:
    """Raise the latest signal's exception again if one arrived (for code that reaches this in its normal course:
    the exception raised then was lost)."""
    import signal as signals
    if _RECEIVED:
        number = _RECEIVED[-1]
        raise KeyboardInterrupt if number == signals.SIGINT else Terminated(number)


def exit_reason(code: int) -> str:
    """A child process's exit code in words: "exit 1", "killed by SIGSEGV" (a negative code is the signal's)."""
    import signal as signals
    if code >= 0:
        return f"exit {code}"
    try:
        return f"killed by {signals.Signals(-code).name}"
    except ValueError:
        return f"killed by signal {-code}"
