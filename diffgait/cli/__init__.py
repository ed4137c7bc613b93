"""The ``diffgait`` command line: one module per command, each with ``register(subparsers)`` and ``run(args)``.

Degrees, mm and Hz at this edge; SI inside. Every error a user can cause (a bad value, an
unknown preset, an unreadable or malformed file) ends in one line on stderr,
``diffgait: error: ...``, and exit status 2, with no traceback; Ctrl-C ends in one line too.
"""

from __future__ import annotations

import os
import signal
import sys


def _interrupted_while_starting(signum, frame):
    """Ctrl-C before a command has begun its work: one line and exit 130, whatever is loading.

    Raising ``KeyboardInterrupt`` here would print a traceback from the middle of an import, or
    be swallowed by a library callback (the command would then run on and exit 0)."""
    os.write(2, b"diffgait: interrupted while starting; nothing was run or written\n")
    os._exit(130)


if signal.getsignal(signal.SIGINT) is signal.default_int_handler:  # a plain process (not a host's own handler)
    try:
        signal.signal(signal.SIGINT, _interrupted_while_starting)
    except ValueError:  # not the main thread
        pass

import argparse  # noqa: E402

from diffgait.cli import (animate, calibrate, command_map, evaluate, export, fit, gait, optimize, plan, robot,  # noqa: E402
                          schedule, simulate, suggest, sweep)
from diffgait.cli import _common  # noqa: E402
from diffgait.cli._common import UsageError  # noqa: E402

__all__ = ["main", "build_parser", "UsageError", "COMMANDS"]

COMMANDS = (gait, animate, export, evaluate, simulate, optimize, sweep, fit, schedule, plan, robot, calibrate, suggest,
            command_map)


def build_parser() -> argparse.ArgumentParser:
    from diffgait import __version__

    parser = _common.Parser(prog="diffgait", description="Gait planning for multi-joint robotic fish.")
    parser.add_argument("--version", action="version", version=f"diffgait {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in COMMANDS:
        module.register(sub)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    argv_given = argv
    argv = sys.argv[1:] if argv is None else list(argv)
    args = parser.parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", True)
    from diffgait import _interrupt, _io
    from diffgait._cache import enable_compilation_cache

    enable_compilation_cache()  # persistent XLA cache; $DIFFGAIT_CACHE_DIR overrides, "off" disables
    program = argv_given is None  # the diffgait program itself (not a caller's main(argv)): ends without teardown
    mark = len(_io.WRITTEN)  # the files this command writes are those listed after it
    _interrupt.install(lambda: f"diffgait: interrupted; {_resume_hint(args, argv, _io.WRITTEN[mark:])}")
    try:
        try:
            status = args.run(args)
            _interrupt.check()  # a Ctrl-C that a library callback swallowed still ends the command as interrupted
            return status
        except (ValueError, OSError) as e:
            _interrupt.check()  # an error raised on the way out of a Ctrl-C is the Ctrl-C
            msg = str(e).splitlines()[0] if str(e) else type(e).__name__
            print(f"diffgait: error: {_common.printable(msg)}", file=sys.stderr)
            return 2
    except KeyboardInterrupt:
        if not _interrupt.claim():  # the watchdog is ending the process with the same line
            import time

            time.sleep(60)
        print(f"diffgait: interrupted; {_resume_hint(args, argv, _io.WRITTEN[mark:])}", file=sys.stderr)
        if program:  # XLA's threads may still be computing: no interpreter teardown under them
            sys.stderr.flush()
            os._exit(_interrupt.STATUS)
        return _interrupt.STATUS
    finally:
        _interrupt.uninstall()


def _resume_hint(args, argv, written=()) -> str:
    """What was saved and how to go on, for the one line Ctrl-C prints; ``written``: the files this
    command wrote before it stopped (``diffgait._io.WRITTEN``)."""
    import shlex

    again = " ".join(["diffgait"] + [shlex.quote(a) for a in argv] + ([] if "--resume" in argv else ["--resume"]))
    if args.command == "optimize":
        from diffgait.optimize_job import checkpoint_exists

        if args.checkpoint and checkpoint_exists(args.checkpoint):
            return f"the last checkpoint is in {args.checkpoint}; continue with: {again}"
        if args.checkpoint:
            return (f"stopped before the first checkpoint, so nothing was saved in {args.checkpoint}; "
                    "run the command again" + (" without --resume" if "--resume" in argv else "") + " to start over")
        return "nothing was saved (give --checkpoint DIR to make a run resumable)"
    if args.command == "plan":
        import os

        kept = getattr(args, "plan_kept", None)  # set by plan once this run has written DIR/plan.toml
        if kept and os.path.exists(kept):
            drop = {"--from"}
            rest, skip = [], False
            for a in argv:  # the same command, starting from the plan kept
                if skip:
                    skip = False
                    continue
                if a in drop:
                    skip = True
                    continue
                if not a.startswith("--from="):
                    rest.append(a)
            go_on = " ".join(["diffgait"] + [shlex.quote(a) for a in rest] + ["--from", shlex.quote(kept)])
            return f"the best plan so far is in {kept}; go on from it with: {go_on}"
        if args.out:
            from diffgait import planner

            older = os.path.exists(os.path.join(args.out, "plan.toml"))
            return (f"stopped before the first plan was kept (every {planner.CHECKPOINT_STEPS} steps), so this run "
                    f"saved nothing in {args.out}" + ("; the plan.toml there is an earlier run's" if older else "")
                    + "; run the command again to start over")
        return "nothing was saved (give --out DIR to keep the best plan so far in DIR/plan.toml)"
    if args.command == "sweep":
        return f"finished chunks are kept under {args.out}.parts; continue with: {again}"
    if args.command in ("schedule", "fit", "simulate", "animate", "gait"):  # several files, each written whole
        return ("files are written atomically: each one present is complete, though one this run had not reached "
                "may be from an earlier run; run the same command again to write them all")
    if written:
        shown = ", ".join(_common.printable(w) for w in written[:3]) + (f" and {len(written) - 3} more"
                                                                        if len(written) > 3 else "")
        return f"it had written {shown} (each file whole) and nothing after; run the command again to finish"
    return "nothing was written"


if __name__ == "__main__":
    sys.exit(main())
