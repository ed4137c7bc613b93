"""Every figure and animation diffgait draws (matplotlib, Agg; Pillow for GIFs), by subject.

* ``gaits``: a gait's frames (fin rays from behind and the side, a chain from above),
  ``gait_still`` (its frame at a time), ``animate_gait`` (one period), ``animate_swim`` (a
  free-swimming body's path);
* ``fits``: ``fit_figure`` (recorded against fitted midlines, envelope and phase, residuals)
  and ``animate_fit``;
* ``optimisation``: ``optimisation_figures`` (loss history, the gaits) and
  ``animate_comparison`` (baseline and optimised side by side);
* ``sweeps``: ``sweep_map`` (an objective map);
* ``schedules``: ``schedule_figure`` (a plan's joint angles and speeds), ``path_figure`` (a schedule's
  transient path, ``diffgait.transient``) and ``animate_table``;
* ``routes``: ``route_figure`` (a route followed in closed loop, ``diffgait.follow``);
* ``_base``: pyplot, writing a figure in the format its suffix names (``save_figure``),
  the path, frame-rate checks and ``write_animation``.

Stills are written in the format their suffix names (png, jpg/jpeg, svg, pdf; a gait's still
also gif), anything else refused; animations are looping GIFs (Pillow) or MP4s (ffmpeg on the
PATH). Every frame of an animation is drawn by the same function as the still of the same gait,
labelled with the time, the units and the gait's parameters. Animations cover one period in
``frames`` frames (default 36) at ``fps`` frames per second; the defaults keep a GIF well under
2 MB. matplotlib is imported on first use, not with this package.

The experiments' own figures live in their scripts (``experiments/``).
"""

from diffgait.plot._base import (_COLOURS, ANIMATION_FORMATS, DPI, FIGURE_FORMATS, FRAME_SIZE, MAX_FPS, MAX_FRAMES,
                                 MIN_FPS, STILL_FORMATS, _pyplot, check_animation_path, check_figure_path, check_fps,
                                 check_still_path, save_figure, save_image, write_animation)
from diffgait.plot.fits import animate_fit, fit_figure
from diffgait.plot.gaits import animate_gait, animate_swim, check_frames, gait_frames, gait_still
from diffgait.plot.optimisation import animate_comparison, optimisation_figures
from diffgait.plot.routes import route_figure
from diffgait.plot.schedules import animate_table, path_figure, schedule_figure
from diffgait.plot.sweeps import sweep_map

__all__ = ["animate_swim", "schedule_figure", "path_figure", "route_figure", "animate_table", "fit_figure", "optimisation_figures", "sweep_map",
           "gait_frames", "animate_gait", "gait_still", "animate_comparison", "animate_fit", "write_animation",
           "save_figure", "save_image", "check_animation_path", "check_figure_path", "check_still_path", "check_fps",
           "check_frames", "FRAME_SIZE", "DPI", "MAX_FRAMES", "MIN_FPS", "MAX_FPS", "ANIMATION_FORMATS",
           "FIGURE_FORMATS", "STILL_FORMATS"]
