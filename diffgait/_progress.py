"""What a long command says on stderr while it works, and the files it wrote.

One behaviour for every long run (``optimize``, ``plan``, ``suggest``, ``calibrate``,
``command-map``, ``sweep``, ``fit``, ``simulate``):

* stderr a terminal: a progress bar (tqdm) that a finished run clears;
* stderr not a terminal (a log, CI, a notebook): a heartbeat, one line every ``HEARTBEAT_S``
  seconds of wall time, e.g. ``diffgait plan: 1,200 of 3,000 steps (40 %), 37 s elapsed, about
  55 s left``, and a last line saying when it ended, once a run has said anything at all (a run
  shorter than ``HEARTBEAT_S`` prints nothing);
* ``quiet`` (the commands' ``--quiet``): neither.

The library layers never import the command line: a long loop takes a ``progress`` callback
and calls it between its compiled chunks as ``progress(done, total)``, where ``total`` may be
None (not known) and ``done`` counts in the loop's own unit (steps, points, simulated s). A
``Progress`` is such a callback; ``phase`` names the part of a run a callback is told about
(``progress(done, total, what)``), so one bar follows a run of several parts (a robust
optimisation and then the nominal one it is compared with). A small thread keeps the
heartbeat (and the bar's clock) going while a chunk, or a compilation, runs for longer than
the interval; it only ever writes to the stream.

``wrote(*paths)`` is the line every command that writes files ends with:
``diffgait: wrote plan.h``.
"""

from __future__ import annotations

import sys
import threading
import time

from diffgait._budget import human_time

__all__ = ["HEARTBEAT_S", "TICK_S", "Progress", "phase", "wrote", "add_quiet_option", "QUIET_HELP"]

HEARTBEAT_S = 15.0
"""s of wall time between two heartbeat lines (stderr not a terminal); tests shrink it."""
TICK_S = 1.0
"""s between the ticker's looks at the clock (at most ``HEARTBEAT_S / 4``)."""
QUIET_HELP = "no progress bar or heartbeat on stderr (warnings, errors and the files written are still said)"


def add_quiet_option(parser) -> None:
    """``--quiet`` on a long command's argparse parser (``args.quiet``)."""
    parser.add_argument("--quiet", action="store_true", help=QUIET_HELP)


def wrote(*paths, stream=None) -> None:
    """One line on stderr naming the files written, in order (None entries skipped; none: nothing).
    While a ``Progress`` runs, its ``wrote`` says it without breaking the bar."""
    line = _wrote_line(paths)
    if line:
        _write(stream or sys.stderr, line + "\n")


def _wrote_line(paths) -> str:
    names = [str(p) for p in paths if p is not None]
    return f"diffgait: wrote {', '.join(names)}" if names else ""


def phase(progress, what: str):
    """``progress`` told that its counts are of the part of the run called ``what`` (None stays None)."""
    if progress is None:
        return None

    def told(done, total=None, part=None):
        progress(done, total, what if part is None else f"{what}: {part}")

    return told


def _count(x):
    """A count as an int where it is whole (the bar then reads 40/40, not 40.0/40.0)."""
    x = float(x)
    return int(x) if x.is_integer() else x


def _number(x) -> str:
    x = float(x)
    return f"{int(x):,}" if x.is_integer() else f"{x:.4g}"


def _write(stream, text: str) -> None:
    try:
        stream.write(text)
        stream.flush()
    except (OSError, ValueError):  # a closed or broken stream: progress is never worth a failure
        pass


class Progress:
    """The progress of one command's run on ``stream`` (default stderr), as the module doc says.

    Use it as a context manager around the work, and pass it (or ``phase(it, ...)``) as the
    ``progress`` callback of the layers below::

        with Progress("plan", unit="steps", quiet=args.quiet) as bar:
            planner.optimise(task, progress=lambda j, i, v: bar(j * (steps + 1) + i + 1, total))

    Args:
      command: the command's name, the lines' prefix (``diffgait COMMAND: ...``).
      unit: what ``done`` and ``total`` count, plural ("steps", "points", "s simulated").
      quiet: say nothing (``--quiet``).
      stream: where to write (default ``sys.stderr`` as it is at construction).
      clock: seconds, monotonic (default ``time.monotonic``; tests pass a fake one).
      interval: s between heartbeat lines (default ``HEARTBEAT_S`` as it is at construction).
      ticker: run the thread that keeps the heartbeat going between reports (tests of the
        timing logic call ``tick`` themselves instead).
    """

    def __init__(self, command: str, *, unit: str = "steps", quiet: bool = False, stream=None, clock=None,
                 interval: float | None = None, ticker: bool = True):
        self.command, self.default_unit, self.unit, self.bound = command, unit, unit, False
        self.stream = sys.stderr if stream is None else stream
        self.clock = time.monotonic if clock is None else clock
        self.interval = float(HEARTBEAT_S if interval is None else interval)
        if quiet:
            self.mode = "off"
        else:
            try:
                self.mode = "bar" if self.stream.isatty() else "heartbeat"
            except (AttributeError, OSError, ValueError):
                self.mode = "heartbeat"
        self.t0 = self.clock()
        self.last = self.t0  # the last heartbeat line (or the start)
        self.beats = 0  # heartbeat lines written
        self.done, self.total, self.what = 0, None, None
        self._first = None  # (clock, done) of the part's first report: the pace is measured from there
        self._bar = None
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._thread = None
        if ticker and self.mode != "off":
            self._thread = threading.Thread(target=self._tick_loop, name=f"diffgait-{command}-progress", daemon=True)
            self._thread.start()

    # the callback the library layers call --------------------------------------------------
    def __call__(self, done, total=None, what: str | None = None, *, unit: str | None = None,
                 bound: bool = False) -> None:
        """Report ``done`` of ``total`` (None: not known, a stage) in the part ``what`` (a new
        ``what``, or a count that goes back, starts a new part: the bar restarts, the pace is
        measured afresh). ``unit``: the part's, if not the bar's; ``bound``: ``total`` is at most
        what the part takes (a route's time; the time left is then "at most")."""
        if self.mode == "off":
            return
        with self._lock:
            now = self.clock()
            done, total = _count(done), None if total is None else _count(total)
            new_part = what != self.what or done < self.done  # another part, or the count restarted
            if new_part or self._first is None:
                self._first = (now, done)
            self.done, self.total, self.what = done, total, what
            self.unit, self.bound = unit or self.default_unit, bound
            if self.mode == "bar":
                self._draw(new_part)
            else:
                self._beat(now)

    def tick(self) -> None:
        """Look at the clock: a heartbeat line if one is due, the bar's clock redrawn."""
        if self.mode == "off":
            return
        with self._lock:
            if self.mode == "bar":
                if self._bar is not None:
                    self._bar.refresh()
            else:
                self._beat(self.clock())

    def say(self, text: str, *, always: bool = False) -> None:
        """A line of news (a waypoint passed, a trial swum) that does not break the bar;
        ``always``: said even when quiet (a warning)."""
        if self.mode == "off" and not always:
            return
        with self._lock:
            if self._bar is not None:
                self._bar.clear()
                _write(self.stream, text.rstrip("\n") + "\n")
                self._bar.refresh()
            else:
                _write(self.stream, text.rstrip("\n") + "\n")

    def wrote(self, *paths) -> None:
        """``wrote``'s line (said even when quiet), without breaking the bar."""
        line = _wrote_line(paths)
        if line:
            self.say(line, always=True)

    def close(self, finished: bool = True) -> None:
        """Stop the ticker and clear the bar; after a heartbeat, a last line when ``finished``."""
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=5)
        self._thread = None
        with self._lock:
            if self._bar is not None:
                self._bar.close()
                self._bar = None
            if finished and self.mode == "heartbeat" and self.beats:
                self.beats = 0
                _write(self.stream, f"diffgait {self.command}: done, {human_time(self.clock() - self.t0)} in all\n")
            self.mode = "off"

    def __enter__(self):
        return self

    def __exit__(self, kind, value, tb):
        self.close(finished=kind is None)
        return False

    # what is said ------------------------------------------------------------------------
    def line(self, now: float) -> str:
        """The heartbeat line at time ``now`` (the clock's)."""
        parts = [f"diffgait {self.command}"]
        if self.what:
            parts.append(f": {self.what}")
        body = []
        if self.total is not None and self.total > 0:
            body.append(f"{_number(self.done)} of {_number(self.total)} {self.unit} "
                        f"({100 * min(self.done / self.total, 1.0):.0f} %)")
        elif self.done:
            body.append(f"{_number(self.done)} {self.unit}")
        elif self._first is None:
            body.append("starting")
        body.append(f"{human_time(now - self.t0)} elapsed")
        left = self.left(now)
        if left is not None:
            body.append(f"{'at most ' if self.bound else ''}about {human_time(max(left, 1.0))} left")
        return "".join(parts) + ": " + ", ".join(body)

    def left(self, now: float):
        """s left of the part, from its pace since its first report (None where not known)."""
        if self.total is None or self._first is None:
            return None
        t1, d1 = self._first
        if self.done >= self.total:
            return None  # the part is done (what follows it is not known here)
        if self.done > d1 and now > t1:
            pace = (now - t1) / (self.done - d1)
        elif self.done > 0 and now > self.t0:  # one report so far: the pace including the start
            pace = (now - self.t0) / self.done
        else:
            return None
        return pace * (self.total - self.done)

    def _beat(self, now: float) -> None:
        if now - self.last >= self.interval:
            self.last = now
            self.beats += 1
            _write(self.stream, self.line(now) + "\n")

    def _draw(self, new_part: bool) -> None:
        desc = f"diffgait {self.command}" + (f": {self.what}" if self.what else "")
        stage = "{desc}[{elapsed}]" if self.total is None and not self.done else None  # a stage: no count
        if self._bar is None:
            from tqdm import tqdm

            self._bar = tqdm(total=self.total, desc=desc, unit=f" {self.unit}", file=self.stream, leave=False,
                             dynamic_ncols=True, mininterval=0.2, bar_format=stage)
        elif new_part:
            self._bar.bar_format, self._bar.unit = stage, f" {self.unit}"
            self._bar.set_description(desc, refresh=False)
            self._bar.reset(total=self.total)
        elif self._bar.total != self.total:  # a bound raised as the run goes (a route's time)
            self._bar.total = self.total
        step = self.done - self._bar.n
        if step:
            self._bar.update(step)
        if new_part or (self.total is not None and self.done >= self.total):  # a part's start and end are drawn
            self._bar.refresh()

    def _tick_loop(self) -> None:
        every = max(min(TICK_S, self.interval / 4), 1e-3)
        while not self._stop.wait(every):
            self.tick()
