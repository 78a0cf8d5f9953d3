"""Ctrl-C and SIGTERM as an event: what lets ``watch``, ``record`` and a simulation's stream
end cleanly (a recording's summary and index written, every published sample recorded)
instead of wherever the interpreter is when the signal comes."""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, ExitStack, contextmanager
from dataclasses import dataclass
from typing import TypeVar

#: The signals a command takes as "end now, cleanly": Ctrl-C, and the SIGTERM that a batch
#: scheduler (``scancel``, a job's time limit) or ``docker stop`` sends, whose default
#: would end the process on the spot, its recording unwritten.
INTERRUPTING_SIGNALS = (signal.SIGINT, signal.SIGTERM)

T = TypeVar("T")


def how_ended(signal_number: int) -> str:
    """What a command cut short by ``signal_number`` says of it: "interrupted" (Ctrl-C) or
    "ended by SIGTERM"."""
    if signal_number == signal.SIGINT:
        return "interrupted"
    return f"ended by {signal.Signals(signal_number).name}"


@dataclass
class Interruption:
    """What ends a command's loop.

    Attributes
    ----------
    event : threading.Event
        Set by one of :data:`INTERRUPTING_SIGNALS` (in the main thread) or by the loop's
        owner.
    signal_number : int
        The signal that set it; SIGINT until one did.
    """

    event: threading.Event
    signal_number: int = signal.SIGINT

    def end_command(self) -> None:
        """End the command as interrupted: KeyboardInterrupt for Ctrl-C (exit status 130),
        ``SystemExit(128 + n)`` for another signal (143 for SIGTERM)."""
        if self.signal_number == signal.SIGINT:
            raise KeyboardInterrupt
        raise SystemExit(128 + self.signal_number)


@contextmanager
def stop_on_signals(event: threading.Event | None = None) -> Iterator[Interruption]:
    """Within the block, :data:`INTERRUPTING_SIGNALS` set the event (``event``, default a
    new one) of the yielded :class:`Interruption` instead of ending the process, whose loop
    ends when it sees it; the handlers before are restored after. In the main thread only:
    elsewhere no signal reaches the thread, and only the owner sets the event."""
    interruption = Interruption(threading.Event() if event is None else event)
    if threading.current_thread() is not threading.main_thread():
        yield interruption
        return

    def on_signal(number: int, frame) -> None:
        interruption.signal_number = number
        interruption.event.set()

    previous = {number: signal.signal(number, on_signal) for number in INTERRUPTING_SIGNALS}
    try:
        yield interruption
    finally:
        for number, handler in previous.items():
            signal.signal(number, handler)


@contextmanager
def unless_interrupted(open_manager: Callable[[], AbstractContextManager[T]],
                       interruption: Interruption) -> Iterator[T]:
    """The context manager ``open_manager()`` opens, entered, unless a signal set
    ``interruption`` while it was being opened: then the command ends as interrupted
    (:meth:`Interruption.end_command`), whatever the open's own outcome. For an open that
    blocks and does not see the signal (a zenoh client session waiting for its router):
    Ctrl-C then ends the command, not the open's error after its timeout."""
    with ExitStack() as stack:
        try:
            entered = stack.enter_context(open_manager())
        except Exception:
            if interruption.event.is_set():
                interruption.end_command()
            raise
        if interruption.event.is_set():
            interruption.end_command()
        yield entered
