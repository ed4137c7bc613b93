"""Ctrl-C that always stops a run, at once, and writes nothing after it.

The default SIGINT handler raises ``KeyboardInterrupt`` wherever the main thread is. Two things
defeat it: code that swallows the exception there (XLA's garbage-collector callback, whose
exceptions Python only reports as "Exception ignored in: <function _xla_gc_callback ...>", or
a broad ``except``), and a long call into compiled code (an XLA compile or computation), during
which no Python handler runs at all. Measured on ``suggest``, ``calibrate`` and ``plan``: about
one Ctrl-C in four swallowed, the run going on for 3 to 29 s, overwriting its output.

``install`` (the CLI does, around each command) puts a handler in place that

* records the request (``requested``; ``check`` raises again at a safe point, and every file
  write of ``diffgait._io`` calls ``check`` before it replaces a file, so nothing is written after
  Ctrl-C however the exception fared);
* raises ``KeyboardInterrupt`` (not while one is already being handled: the unwinding's own
  clean-up is not cut short);
* starts a watchdog thread that raises it again every ``REPEAT_S`` until the command claims the
  interrupt (``claim``: its ``except KeyboardInterrupt`` clause), so a swallowed one is raised anew;
  and if the main thread has not claimed it within ``STUCK_S`` (it is inside compiled code), prints
  the command's one line (``install``'s ``message``), removes the temporary files of writes under way
  and ends the process with status 130 (``os._exit``: no interpreter teardown under running XLA
  threads, which was seen to crash with a segmentation fault after the message).
"""

from __future__ import annotations

import os
import signal
import sys
import threading

__all__ = ["install", "uninstall", "check", "requested", "claim", "STUCK_S", "REPEAT_S", "STATUS", "TEMPORARIES"]

STUCK_S = 1.5
"""s after Ctrl-C within which the command must have claimed it; else the watchdog ends the process."""
REPEAT_S = 0.2
"""s between the watchdog's repeats of a ``KeyboardInterrupt`` not yet claimed."""
STATUS = 130
"""The exit status of an interrupted command (128 + SIGINT)."""
TEMPORARIES: set[str] = set()
"""The temporary files of the writes under way (``diffgait._io`` keeps it): removed when the watchdog
ends the process."""

_lock = threading.Lock()
_state = {"requested": False, "claimed": False, "generation": 0, "message": None, "previous": None,
          "installed": False, "ending": False}


def _handler(signum, frame):
    with _lock:
        first = not _state["requested"]
        _state["requested"] = True
        if _state["claimed"]:
            return  # the command is ending as interrupted already
        generation = _state["generation"]
    if isinstance(sys.exc_info()[1], KeyboardInterrupt):
        return  # one is being unwound (a finally, an except): let its clean-up finish
    if first and _state["installed"]:
        threading.Thread(target=_watchdog, args=(generation,), name="diffgait-interrupt", daemon=True).start()
    if _in_gc_callback(frame):
        return  # raised there it is only printed ("Exception ignored in"): the watchdog raises it again shortly
    raise KeyboardInterrupt


def _in_gc_callback(frame) -> bool:
    """Whether the signal came inside a garbage-collector callback (XLA's ``_xla_gc_callback``), where
    Python reports an exception as "ignored" and goes on."""
    import gc

    names = {getattr(cb, "__name__", "") for cb in gc.callbacks} | {"_xla_gc_callback"}
    while frame is not None:
        if frame.f_code.co_name in names:
            return True
        frame = frame.f_back
    return False


def _watchdog(generation: int) -> None:
    """Raise the interrupt again until it is claimed; past ``STUCK_S`` end the process (module doc)."""
    import _thread
    import time

    end = time.monotonic() + STUCK_S
    while time.monotonic() < end:
        time.sleep(REPEAT_S)
        with _lock:
            if _state["claimed"] or _state["generation"] != generation:
                return
            _thread.interrupt_main(signal.SIGINT)  # runs _handler in the main thread, once it runs Python
    with _lock:
        if _state["claimed"] or _state["generation"] != generation:
            return
        _state.update(claimed=True, ending=True)
        message = _state["message"]
    try:
        line = message() if callable(message) else message
    except Exception:  # noqa: BLE001 - the message must not keep the process alive
        line = None
    for tmp in list(TEMPORARIES):
        try:
            os.unlink(tmp)
        except OSError:
            pass
    os.write(2, ((line or "diffgait: interrupted") + "\n").encode("utf-8", "replace"))
    os._exit(STATUS)


def install(message=None) -> None:
    """Use the recording handler for SIGINT (main thread only; elsewhere nothing changes).

    ``message``: the one line (or a callable giving it, called at the time) the watchdog prints
    when it has to end a process stuck in compiled code."""
    with _lock:
        _state.update(requested=False, claimed=False, ending=False, generation=_state["generation"] + 1,
                      message=message)
    try:
        previous = signal.signal(signal.SIGINT, _handler)
    except ValueError:  # not the main thread
        return
    _state.update(previous=previous if previous is not _handler else _state["previous"], installed=True)


def uninstall() -> None:
    """Put back the SIGINT handler ``install`` replaced; a watchdog still running stops, and the
    request is forgotten (a later write in this process, outside a command, is not refused)."""
    with _lock:
        _state["generation"] += 1
        _state.update(requested=False, claimed=False, ending=False)
        previous, _state["previous"], _state["installed"] = _state["previous"], None, False
    if previous is not None:
        try:
            signal.signal(signal.SIGINT, previous)
        except ValueError:  # not the main thread
            pass


def claim() -> bool:
    """The command's ``except KeyboardInterrupt``: no more raises; ``False`` if the watchdog is
    already ending the process (the caller then prints nothing and waits for it)."""
    with _lock:
        mine = not _state["ending"]
        _state.update(claimed=True, requested=True)
    return mine


def requested() -> bool:
    """Whether Ctrl-C was pressed since ``install``."""
    return _state["requested"]


def check() -> None:
    """Raise ``KeyboardInterrupt`` if Ctrl-C was pressed since ``install`` (even if it was swallowed)."""
    if _state["requested"]:
        raise KeyboardInterrupt
