"""A stall watchdog and phase timer for the long commands (sweep, play, imitate).

A command opens one ``Watchdog`` (``with Watchdog("experiments.sweep", seconds):``) and names its
phases (``with watchdog.phase("final evaluation"):``, through the module functions, so that
helpers need no watchdog argument); each phase says when it starts and how long it took. Work inside a phase that reports progress calls ``beat()``
(the trainer's ``progress_fn`` does, once per epoch). When nothing has started, ended or beaten
for ``stall_seconds``, the watchdog prints which phase stalled and every thread's Python stack,
then ends the process with ``EXIT_STALLED`` and a one-line error. Files are written atomically
and checkpoints are complete or absent, so the folder is left as after Ctrl-C: finished cells
stay finished, the rest resume.

Two layers, because a stall may hold the GIL: a Python thread that prints the phase, and, 60 s
later, ``faulthandler.dump_traceback_later``, which runs in C without the GIL and exits too.

A command ended from outside (SIGTERM: ``timeout``, a batch system) writes every thread's stack
before it dies, also in the middle of a long compile, so that a cut-off log says where it was.
"""

from __future__ import annotations

import contextlib
import faulthandler
import math
import os
import signal
import sys
import threading
import time

EXIT_STALLED = 3
BACKSTOP_SECONDS = 60.0  # the C-level dump follows the Python one by this much
DEFAULT_STALL_SECONDS = 900.0  # above the longest single compile or evaluation on 2 CPU cores


def check_stall_seconds(value: float | None, option: str = "--stall-timeout") -> float | None:
    """None or 0 (off), else a finite number of seconds > 0."""
    if value is None or value == 0:
        return None
    if not math.isfinite(value) or value < 0:
        raise ValueError(f"{option} must be a finite number of seconds >= 0 (0: off), got {value}")
    return float(value)


class Watchdog:
    """Phases and beats of one command; ``stall_seconds`` None turns the watchdog off (the
    phases still say when they start and how long they took)."""

    def __init__(self, command: str, stall_seconds: float | None, *, log=None, stream=None):
        self.command = command
        self.stall_seconds = check_stall_seconds(stall_seconds)
        self._log = log or (lambda msg: print(msg, flush=True))
        self._stream = stream or sys.stderr
        self._phases: list[str] = []
        self._allowances: list[float] = []  # extra seconds a phase of one long call may go quiet
        self._last = time.monotonic()
        self._done = threading.Event()
        self._thread = None
        if self.stall_seconds is not None:
            self._thread = threading.Thread(target=self._watch, name="pghrl-watchdog", daemon=True)
            self._thread.start()
            self._arm_backstop()

    @property
    def current(self) -> str:
        return " > ".join(self._phases) or "start-up"

    def beat(self, *_args) -> None:
        """Progress: the stall clock starts again (takes and ignores a progress_fn's arguments)."""
        self._last = time.monotonic()
        self._arm_backstop()

    @contextlib.contextmanager
    def phase(self, name: str, *, quiet: bool = False, allowance: float = 0.0):
        """A named phase: logged at its start and end (with seconds) unless ``quiet``. A phase that
        is one long call with no beats inside (a compiled evaluation) may stay quiet for
        ``allowance`` seconds beyond the stall timeout: its expected duration."""
        self._phases.append(name)
        self._allowances.append(max(0.0, float(allowance)) if math.isfinite(allowance) else 0.0)
        self.beat()
        if not quiet:
            self._log(f"{self.current}: started")
        t0 = time.perf_counter()
        try:
            yield self
        finally:
            if not quiet:
                self._log(f"{self.current}: took {time.perf_counter() - t0:.1f} s")
            self._phases.pop()
            self._allowances.pop()
            self.beat()

    def close(self) -> None:
        self._done.set()
        if self.stall_seconds is not None:
            faulthandler.cancel_dump_traceback_later()

    def __enter__(self):
        global _ACTIVE
        self._outer, _ACTIVE = _ACTIVE, self
        self._dump_on_sigterm()
        return self

    def __exit__(self, *exc):
        global _ACTIVE
        _ACTIVE = self._outer
        self.close()
        if self._outer is None:
            faulthandler.unregister(signal.SIGTERM)
        else:
            self._outer._dump_on_sigterm()
        return False

    def _dump_on_sigterm(self) -> None:
        """While this command runs: in C, without the GIL, then the default action (the process
        ends as before)."""
        faulthandler.register(signal.SIGTERM, file=self._fault_file(), all_threads=True, chain=True)

    def _fault_file(self):
        """faulthandler writes to a file descriptor: the stream's, or the process's stderr where
        the stream has none (a test's captured output)."""
        try:
            self._stream.fileno()
            return self._stream
        except (AttributeError, OSError, ValueError):
            return sys.__stderr__

    def _arm_backstop(self) -> None:
        if self.stall_seconds is not None and not self._done.is_set():
            faulthandler.dump_traceback_later(
                self._limit() + BACKSTOP_SECONDS, repeat=False, file=self._fault_file(), exit=True
            )

    def _limit(self) -> float:
        return self.stall_seconds + sum(self._allowances)

    def _watch(self) -> None:
        while not self._done.wait(min(5.0, self.stall_seconds / 4)):
            idle = time.monotonic() - self._last
            if idle >= self._limit():
                self._fire(idle)

    def _fire(self, idle: float) -> None:
        s = self._stream
        print(
            f"\n{self.command}: no progress in phase '{self.current}' for {idle:.0f} s "
            f"(stall timeout {self._limit():g} s); every thread's Python stack:",
            file=s,
            flush=True,
        )
        s.flush()
        faulthandler.dump_traceback(file=self._fault_file(), all_threads=True)
        print(
            f"error: {self.command} stalled in phase '{self.current}' and was stopped after {idle:.0f} s "
            "without progress; finished work is kept and the same command resumes the rest",
            file=s,
            flush=True,
        )
        os._exit(EXIT_STALLED)


_ACTIVE: Watchdog | None = None
_QUIET = Watchdog("(none)", None, log=lambda msg: None)  # phases outside any command: no output


def phase(name: str, *, quiet: bool = False, allowance: float = 0.0):
    """A phase of the command's watchdog (see ``Watchdog.phase``); silent outside a command."""
    return (_ACTIVE or _QUIET).phase(name, quiet=quiet, allowance=allowance)


def beat(*_args) -> None:
    """Progress for the command's watchdog (usable as a ``progress_fn``); nothing outside one."""
    if _ACTIVE is not None:
        _ACTIVE.beat()
