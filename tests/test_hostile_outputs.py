"""Hostile inputs at the outputs: C headers that compile whatever the names hold, figures in the
format their suffix names, runs and animations refused before any work, one line each."""

import argparse
import re
import shutil
import subprocess
import types
from pathlib import Path

import numpy as np
import pytest

from diffgait import export, plot, schedule
from diffgait.cli import _resume_hint, main

FISH4 = Path(__file__).resolve().parent / "fixtures" / "robots" / "fish4.toml"

HOSTILE = ["j*/1 int x; /*", 'j"2\\', "\U0001F41F??/", "??=??(end", "a\nint x;\n#error injected", "\u00e9\u4e2d"]

PROGRAM = r"""
#include <stdio.h>
#include "gait.h"
static int x = 3; /* an `int x;` let into the header would clash with this */
int main(void) {
    int j, k;
    for (j = 0; j < DIFFGAIT_N_JOINTS; j++) {
        const unsigned char *p = (const unsigned char *)diffgait_joint_names[j];
        for (; *p; p++) printf("%02x", *p);
        printf(" %.3f\n", diffgait_limit_deg[j]);
    }
    for (k = 0; k < DIFFGAIT_N_SAMPLES; k++)
        for (j = 0; j < DIFFGAIT_N_JOINTS; j++) printf("%d\n", (int)diffgait_counts[k][j]);
    return x - 3;
}
"""


def _compile_and_run(header: str, tmp_path):
    """Compile ``header`` into a program printing its names (hex bytes) and counts, strictly; its lines."""
    cc = shutil.which("cc")
    assert cc is not None, "a C compiler (cc) is part of this project's test machine"
    (tmp_path / "gait.h").write_text(header, encoding="utf-8")
    (tmp_path / "main.c").write_text(PROGRAM)
    build = subprocess.run([cc, "-std=c99", "-trigraphs", "-pedantic", "-Wall", "-Wextra", "-Werror", "-o",
                            str(tmp_path / "prog"), str(tmp_path / "main.c")], capture_output=True, text=True)
    assert build.returncode == 0, build.stderr
    run = subprocess.run([str(tmp_path / "prog")], capture_output=True, text=True, timeout=30)
    assert run.returncode == 0
    return run.stdout.splitlines()


def _table(joints, n=5):
    t = np.arange(n) / 10.0
    angles = 0.3 * np.sin(2 * np.pi * t[:, None] + np.arange(len(joints)))
    speeds = 0.6 * np.pi * np.cos(2 * np.pi * t[:, None] + np.arange(len(joints)))
    return export.servo_table(joints, t, angles, speeds, np.full(len(joints), 1.0), 10.0, rate=10.0)


def test_a_header_with_hostile_names_compiles_and_holds_them_byte_for_byte(tmp_path):
    table = _table(HOSTILE)
    meta = {"preset": "fish */ int x; /*\n#error x", "plan": "a*/b\\\n.toml", "label": "\U0001F41F??/"}
    header = export.to_c_header(table, meta)
    out = _compile_and_run(header, tmp_path)
    names = [line.split(" ")[0] for line in out[:len(HOSTILE)]]
    assert names == [name.encode("utf-8").hex() for name in HOSTILE]
    assert [int(v) for v in out[len(HOSTILE):]] == table.counts.ravel().tolist()
    assert export.read_c_header(header)["joints"] == HOSTILE  # and it reads back
    # the comment is still one comment, closed once, before the guard
    comment = header[:header.index("*/") + 2]
    assert header.index("*/") > header.rindex(" * ") and comment.count("/*") == 1 and "#ifndef" not in comment


@pytest.mark.parametrize("text", ["a*/b", "x\n#error e", "q??/", "\\", "/*", "**//", "\U0001F41F"])
def test_c_string_and_comment_escapes_round_trip_and_close_nothing(text):
    lit = export.c_string(text)
    assert export.c_unstring(lit) == text and lit.isascii() and "??" not in lit
    com = export.c_comment(text)
    assert "*/" not in com and "/*" not in com and "\n" not in com and "??" not in com
    assert re.search(r"\\(?![xnrtu])", com) is None  # every backslash starts an escape: none can splice a line


def test_schedule_header_from_a_hostile_robot_and_plan_path_compiles(tmp_path, capsys):
    robot = FISH4.read_text().replace('name = "fish4"', 'name = "fish */ int x; /* \U0001F41F"')
    robot = robot.replace("[chain]", '[chain]\nnames = ["j*/1", "j\\"2\\\\", "\U0001F41F??/", "??=4"]')
    folder = tmp_path / "n\nint x;\n#error e" / "a*"
    folder.mkdir(parents=True)
    (folder / "fish.toml").write_text(robot, encoding="utf-8")
    plan = folder / "b.toml"
    plan.write_text('robot = "fish.toml"\nrate_hz = 4\n[[segment]]\nduration_s = 2.5\nfrequency_hz = 0.5\n')
    out = tmp_path / "s.h"
    assert main(["schedule", str(plan), "--out", str(out)]) == 0
    capsys.readouterr()
    lines = _compile_and_run(out.read_text(encoding="utf-8"), tmp_path)
    names = [line.split(" ")[0] for line in lines[:4]]
    assert names == [n.encode().hex() for n in ["j*/1", 'j"2\\', "\U0001F41F??/", "??=4"]]


def test_export_check_applies_the_servo_torque_as_robot_check_does(tmp_path, monkeypatch, capsys):
    from diffgait import multibody

    seen = []

    def swim_gait(preset, params, angle="paper", **options):  # the torques robot check finds, without the solve
        seen.append((preset.name, float(params.frequency), angle))
        return types.SimpleNamespace(torque_peak=np.array([2e-3, 2e-3, 1e-3, 3e-4]))

    monkeypatch.setattr(multibody, "swim_gait", swim_gait)
    weak = tmp_path / "weak.toml"
    weak.write_text(FISH4.read_text().replace("torque_n_m = 0.25", "torque_n_m = 1e-9"))
    assert main(["export", "--robot", str(weak), "--check", "--rate", "20"]) == 1
    report = capsys.readouterr().out
    assert report.count("TORQUE OVER") == 4 and "1e-09" in report
    assert main(["export", "--robot", str(FISH4), "--check", "--rate", "20"]) == 0  # 0.25 N m: within
    assert "TORQUE" not in capsys.readouterr().out
    assert seen == [("fish4", 1.0, "paper")] * 2


def _no_work(monkeypatch):
    from diffgait import multibody
    from diffgait.cli import _common

    def refuse(*a, **k):
        raise AssertionError("the work started before the refusal")

    monkeypatch.setattr(multibody, "preset_body", refuse)
    monkeypatch.setattr(multibody, "gait_harmonics", refuse)
    return _common


@pytest.mark.parametrize("argv,message", [
    (["--seconds", "1e9"], r"seconds = 1e\+09 s is 1.25e\+12 steps of 0.0008 s; at most 5e\+06 steps \(4000 s"),
    (["--frequency", "1e6"], r"seconds = 60 s is 9.6e\+08 steps .*; at most 5e\+06 steps \(0.3125 s at 1e\+06 Hz\)"),
    (["--frequency", "1e-3"], r"a gait of 0.001 Hz needs at least 6 periods .* give a frequency of at least 0.0015 Hz"),
    (["--frequency", "1e-300"], r"a gait of 1e-300 Hz needs at least 6 periods of 1e\+300 s"),
])
def test_simulate_refuses_a_run_too_big_before_any_work(argv, message, monkeypatch, capsys):
    _no_work(monkeypatch)
    assert main(["simulate", "--preset", "carangiform4", *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and re.search(message, err), err


def test_simulate_refuses_mjcf_and_animation_in_one_file(tmp_path, monkeypatch, capsys):
    _no_work(monkeypatch)
    out = str(tmp_path / "m.gif")
    assert main(["simulate", "--preset", "carangiform4", "--mjcf", out, "--animate", out]) == 2
    assert "--animate" in capsys.readouterr().err and not Path(out).exists()


@pytest.mark.parametrize("argv,message", [
    (["--fps", "1e-9"], "fps = 1e-09 must lie in [0.01, 100] frames per second"),
    (["--fps", "nan"], "fps = nan must lie in"),
    (["--fps", "1e9"], "fps = 1e+09 must lie in"),
    (["--frames", "0"], "frames = 0 must be a whole number from 1 to 2000"),
    (["--frames", "100000"], "frames = 100000 must be a whole number from 1 to 2000"),
    (["--still", "OUT"], "is the same file as --out"),
    (["--still", "s.txt"], "--still s.txt: the file ends in .txt; give one of .png, .jpg, .jpeg, .svg, .pdf, .gif"),
    (["--still", "s"], "--still s: the file has no suffix"),
])
def test_animate_refuses_before_drawing(argv, message, tmp_path, monkeypatch, capsys):
    from diffgait.cli import _common

    def refuse(*a, **k):
        raise AssertionError("the work started before the refusal")

    monkeypatch.setattr(_common, "gait_setup", refuse)
    monkeypatch.chdir(tmp_path)
    out = "a.gif"
    argv = [out if a == "OUT" else a for a in argv]
    assert main(["animate", "--preset", "knifefish8", "--out", out, *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err
    assert list(tmp_path.iterdir()) == []


def test_a_still_is_written_in_the_format_its_suffix_names(tmp_path):
    from PIL import Image

    import diffgait as dg

    preset = dg.get_preset("knifefish8")
    params = preset.gait_params()
    magic = {"s.png": b"\x89PNG", "s.gif": b"GIF8", "s.jpg": b"\xff\xd8\xff", "s.jpeg": b"\xff\xd8\xff",
             "s.svg": b"<?xml", "s.pdf": b"%PDF"}
    for name, head in magic.items():
        plot.gait_still(preset, params, tmp_path / name)
        assert (tmp_path / name).read_bytes()[:len(head)] == head, name
    sizes = {n: Image.open(tmp_path / n).size for n in ("s.png", "s.gif", "s.jpg")}
    assert len(set(sizes.values())) == 1  # the same frame in each
    with pytest.raises(ValueError, match=r"still .*s\.bmp: the file ends in \.bmp; give one of"):
        plot.gait_still(preset, params, tmp_path / "s.bmp")
    assert not (tmp_path / "s.bmp").exists()


def test_figures_refuse_a_suffix_they_cannot_write(tmp_path, capsys):
    plan = tmp_path / "plan.toml"
    plan.write_text('robot = "manta"\n[[segment]]\nduration_s = 3\n')
    for bad in ("fig.txt", "fig"):
        assert main(["schedule", str(plan), "--figure", str(tmp_path / bad), "--out", str(tmp_path / "s.csv")]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "give one of .png, .jpg, .jpeg, .svg, .pdf" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plan.toml"]  # refused before the table was written
    assert main(["schedule", str(plan), "--figure", str(tmp_path / "s.png"), "--out", str(tmp_path / "s.png")]) == 2
    assert "is the same file as --out" in capsys.readouterr().err


def test_a_plan_with_too_low_a_rate_is_one_line(tmp_path):
    with pytest.raises(ValueError, match=r"4 s at rate_hz = 0.001 is 0 sample\(s\); at least 2 \(rate_hz >= 0.5"):
        schedule.plan_from_dict({"robot": "manta", "rate_hz": 0.001, "segment": [{"duration_s": 4}]})


@pytest.mark.parametrize("command", ["schedule", "fit"])
def test_ctrl_c_on_commands_that_write_several_files_does_not_say_nothing_was_written(command):
    hint = _resume_hint(argparse.Namespace(command=command), [command, "x"])
    assert "nothing was written" not in hint and "atomically" in hint
