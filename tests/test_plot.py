"""Figures and animations (diffgait.plot): every animation kind is written, readable by Pillow,
has the frames and size asked for, and its first frame is the still of the same gait."""


import numpy as np
import pytest
from PIL import Image

import diffgait as dg
from diffgait import bodyframe, datasets, fit, plot, robots
from diffgait.cli import main

from pathlib import Path

FISH4 = Path(__file__).resolve().parent / "fixtures" / "robots" / "fish4.toml"


def _frames(path):
    with Image.open(path) as im:
        n = getattr(im, "n_frames", 1)
        size = im.size
        im.seek(0)
        first = np.asarray(im.convert("RGB"), dtype=float)
        durations = im.info.get("duration")
    return n, size, first, durations


@pytest.mark.parametrize("robot", ["knifefish8", pytest.param("paper-serial", marks=pytest.mark.slow),
                                   pytest.param("fish4", marks=pytest.mark.slow)])
def test_gait_animation_frames_size_and_first_frame_is_the_still(robot, tmp_path):
    preset = robots.load(FISH4) if robot == "fish4" else dg.get_preset(robot)
    params = preset.gait_params(m=1.4, harmonics=3)
    gif, png = tmp_path / "a.gif", tmp_path / "a.png"
    plot.animate_gait(preset, params, gif, frames=12, fps=12)
    plot.gait_still(preset, params, png)
    n, size, first, duration = _frames(gif)
    assert n == 12 and size == (int(plot.FRAME_SIZE[0] * plot.DPI), int(plot.FRAME_SIZE[1] * plot.DPI))
    assert duration == pytest.approx(1000 / 12, abs=10)  # GIF stores centiseconds
    assert gif.stat().st_size < 2_000_000
    still_image = Image.open(png).convert("RGB")
    assert still_image.size == (first.shape[1], first.shape[0])
    # the same drawing: the still, put through the GIF's palette, is the first frame
    quantised = np.asarray(still_image.quantize(colors=plot._COLOURS, method=2, dither=0).convert("RGB"), dtype=float)
    assert np.mean(np.abs(quantised - first)) < 0.05
    # and the frames move: the last frame is not the first
    with Image.open(gif) as im:
        im.seek(n - 1)
        last = np.asarray(im.convert("RGB"), dtype=float)
    assert np.mean(np.abs(last - first)) > 0.5


@pytest.mark.slow
def test_fit_and_comparison_animations(tmp_path):
    mid = bodyframe.preprocess(datasets.load("lamprey"))
    res = fit.fit_midlines(mid)  # the default fit: the program the fit tests trace (diffgait._aot keeps it)
    gif = tmp_path / "fit.gif"
    plot.animate_fit(res, gif, max_frames=15)
    n, size, _, _ = _frames(gif)
    assert n == 15 or n == len(range(0, mid.t.size, int(np.ceil(mid.t.size / 15))))
    p = dg.get_preset("knifefish8")
    gif2 = tmp_path / "cmp.gif"
    plot.animate_comparison(p, p.gait_params(), p.gait_params(m=1.6, harmonics=3, wavelength=0.4), gif2, frames=8)
    n2, size2, _, _ = _frames(gif2)
    assert n2 == 8 and size2[0] > size[0]


@pytest.mark.slow
def test_animate_command_and_bad_paths(tmp_path, capsys):
    out = tmp_path / "g.gif"
    assert main(["animate", "--preset", "manta", "--frames", "6", "--out", str(out), "--still", str(tmp_path / "s.png")]) == 0
    assert _frames(out)[0] == 6 and (tmp_path / "s.png").stat().st_size > 0
    capsys.readouterr()
    assert main(["animate", "--preset", "manta", "--out", str(tmp_path / "g.avi")]) == 2
    assert "must end in .gif or .mp4" in capsys.readouterr().err
    assert main(["animate", "--preset", "manta", "--out", str(tmp_path / "missing" / "g.gif")]) == 2
    err = capsys.readouterr().err
    assert "does not exist" in err and not (tmp_path / "missing").exists()
    assert main(["animate", "--preset", "manta", "--frames", "0", "--out", str(out)]) == 2
    assert "frames = 0 must be a whole number from 1" in capsys.readouterr().err
    assert main(["gait", "--preset", "knifefish8", "--animate", str(tmp_path / "k.gif"), "--out", str(tmp_path / "k.csv")]) == 0
    assert _frames(tmp_path / "k.gif")[0] == 36
