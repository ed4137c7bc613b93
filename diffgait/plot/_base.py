"""What every figure shares: pyplot (Agg, imported on first use), writing a figure or an image in
the format its file name asks for, and animations (looping GIFs with Pillow, MP4s with ffmpeg).

Stills: ``.png``, ``.jpg`` / ``.jpeg``, ``.svg``, ``.pdf`` (matplotlib) and, for a gait's still,
``.gif`` too (Pillow); any other suffix is refused in one line naming the allowed ones, before
any drawing. Every file is written atomically (``diffgait._io``).
"""

from __future__ import annotations

import io
import math
import shutil
from pathlib import Path

import numpy as np

__all__ = ["FRAME_SIZE", "DPI", "MAX_FRAMES", "MIN_FPS", "MAX_FPS", "ANIMATION_FORMATS", "FIGURE_FORMATS", "STILL_FORMATS",
           "save_figure", "save_image", "check_figure_path", "check_still_path", "check_animation_path",
           "check_fps", "write_animation"]

FRAME_SIZE = (8.0, 3.4)  # inches at DPI: 640 x 272 pixels
DPI = 80
MAX_FRAMES = 2000
MIN_FPS = 0.01  # a frame every 100 s
MAX_FPS = 100.0
ANIMATION_FORMATS = (".gif", ".mp4")
FIGURE_FORMATS = {".png": "png", ".jpg": "jpeg", ".jpeg": "jpeg", ".svg": "svg", ".pdf": "pdf"}  # matplotlib
STILL_FORMATS = {**FIGURE_FORMATS, ".gif": "gif"}  # a rendered frame: Pillow for the raster ones
_RASTER = ("png", "jpeg", "gif")
_COLOURS = 96  # palette of a GIF frame


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path, dpi: int = 110, what: str = "figure", **savefig) -> Path:
    """Write a matplotlib figure to ``path`` atomically, in the format its suffix names
    (``FIGURE_FORMATS``: png, jpg/jpeg, svg, pdf; else ``ValueError`` naming them); ``savefig``:
    more keywords of ``Figure.savefig`` (e.g. ``bbox_inches="tight"``)."""
    from diffgait._io import atomic_write_bytes

    fmt = check_figure_path(path, what)
    buf = io.BytesIO()
    fig.savefig(buf, format=fmt, dpi=dpi, **savefig)
    atomic_write_bytes(path, buf.getvalue())
    return Path(path)


def _format_of(path, formats: dict, what: str) -> str:
    suffix = Path(path).suffix.lower()
    if suffix not in formats:
        allowed = ", ".join(formats)
        got = f"ends in {suffix}" if suffix else "has no suffix"
        raise ValueError(f"{what} {path}: the file {got}; give one of {allowed}")
    return formats[suffix]


def check_figure_path(path, what: str = "figure") -> str:
    """The format of a figure's file (``FIGURE_FORMATS``, by its suffix); ``ValueError`` otherwise."""
    return _format_of(path, FIGURE_FORMATS, what)


def check_still_path(path, what: str = "still") -> str:
    """The format of a gait's still (``STILL_FORMATS``, by its suffix); ``ValueError`` otherwise."""
    return _format_of(path, STILL_FORMATS, what)


def save_image(image, path, what: str = "still") -> Path:
    """Write a PIL image (a rendered frame) to ``path`` as PNG, JPEG or GIF, by its suffix, atomically."""
    from diffgait._io import atomic_write_bytes

    fmt = check_still_path(path, what)
    if fmt not in _RASTER:
        raise ValueError(f"{what} {path}: an image is written as {', '.join(_RASTER)}, not {fmt}")
    buf = io.BytesIO()
    image.save(buf, format=fmt.upper())
    atomic_write_bytes(path, buf.getvalue())
    return Path(path)


def check_animation_path(path) -> str:
    """The animation format of ``path`` (``"gif"`` or ``"mp4"``); ``ValueError`` otherwise."""
    suffix = Path(path).suffix.lower()
    if suffix not in ANIMATION_FORMATS:
        raise ValueError(f"animation {path}: the file must end in .gif or .mp4")
    if suffix == ".mp4" and shutil.which("ffmpeg") is None:
        raise ValueError(f"animation {path}: an MP4 needs ffmpeg on the PATH, which is not there; write a .gif")
    return suffix[1:]


def check_fps(fps) -> float:
    """``fps`` (frames per second) as a float in [``MIN_FPS``, ``MAX_FPS``]; ``ValueError`` otherwise.

    The floor keeps a frame's delay (100 s at most) inside a GIF's 16-bit count of centiseconds.
    """
    v = float(fps)
    if not (math.isfinite(v) and MIN_FPS <= v <= MAX_FPS):
        raise ValueError(f"fps = {v:g} must lie in [{MIN_FPS:g}, {MAX_FPS:g}] frames per second")
    return v


def _render(fig):
    from PIL import Image

    fig.canvas.draw()
    return Image.fromarray(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())


def write_animation(images, path, fps: float) -> Path:
    """Write PIL images as a looping GIF (adaptive palette) or an MP4 (ffmpeg), atomically."""
    from diffgait._io import atomic_write_bytes

    fmt = check_animation_path(path)
    fps = check_fps(fps)
    if fmt == "gif":
        pal = [im.quantize(colors=_COLOURS, method=2, dither=0) for im in images]
        buf = io.BytesIO()
        pal[0].save(buf, format="GIF", save_all=True, append_images=pal[1:], duration=int(round(1000 / fps)),
                    loop=0, optimize=True, disposal=1)
        atomic_write_bytes(path, buf.getvalue())
        return Path(path)
    import subprocess
    import tempfile

    w, h = images[0].size
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "a.mp4"
        cmd = ["ffmpeg", "-loglevel", "error", "-y", "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{w}x{h}",
               "-r", f"{fps:g}", "-i", "-", "-pix_fmt", "yuv420p", "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", str(out)]
        proc = subprocess.run(cmd, input=b"".join(im.tobytes() for im in images), capture_output=True)
        if proc.returncode != 0:
            raise ValueError(f"animation {path}: ffmpeg failed: {proc.stderr.decode(errors='replace').strip()[:200]}")
        atomic_write_bytes(path, out.read_bytes())
    return Path(path)
