"""``diffgait animate``: a looping animation (GIF, or MP4 with ffmpeg) of one period of a robot's gait."""

from __future__ import annotations

from diffgait import _progress
from diffgait.cli import _common

__all__ = ["register", "run", "add_animate_option", "check_distinct"]


def add_animate_option(p, what: str) -> None:
    """``--animate FILE`` on another command."""
    p.add_argument("--animate", default=None, metavar="FILE.gif",
                   help=f"also write an animation of {what} (.gif, or .mp4 with ffmpeg)")


def register(sub) -> None:
    p = sub.add_parser("animate", help="animate one period of a robot's gait (GIF, or MP4 with ffmpeg)",
                       description="Fin rays: seen from behind and from the side; a chain: from above, on its "
                                   "body wave. Frames are labelled with the time and the gait.")
    _common.add_gait_options(p)
    p.add_argument("--out", required=True, metavar="FILE.gif", help="the animation (.gif or .mp4)")
    p.add_argument("--frames", type=int, default=36, metavar="N", help="frames per period, 1 to 2000 (default 36)")
    p.add_argument("--fps", type=float, default=18.0, metavar="F", help="frames per second, 0.01 to 100 (default 18)")
    p.add_argument("--still", default=None, metavar="FILE.png",
                   help="also write the frame at t = 0 (.png, .jpg, .gif, .svg or .pdf, by the suffix)")
    p.set_defaults(run=run)


def check_distinct(*outputs) -> None:
    """Refuse two outputs of one command that name the same file: ``(flag, path)`` pairs, ``None`` paths skipped."""
    import os

    seen = {}
    for flag, path in outputs:
        if path is None:
            continue
        key = os.path.realpath(path)
        if key in seen:
            raise _common.UsageError(f"{flag} {path} is the same file as {seen[key][0]} {seen[key][1]}; "
                                     "give each output its own name")
        seen[key] = (flag, path)


def run(args) -> int:
    from diffgait import plot

    plot.check_animation_path(args.out)
    plot.check_frames(args.frames)
    plot.check_fps(args.fps)
    if args.still:
        plot.check_still_path(args.still, "--still")
    check_distinct(("--out", args.out), ("--still", args.still))
    _common.check_writable(args.out)
    _common.check_writable(args.still, "--still")
    preset, params = _common.gait_setup(args)
    path = plot.animate_gait(preset, params, args.out, angle=args.angle, frames=args.frames, fps=args.fps)
    if args.still:
        plot.gait_still(preset, params, args.still, angle=args.angle)
    _progress.wrote(path, args.still)
    return 0
