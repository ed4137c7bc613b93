"""Progress on long runs (``diffgait._progress``): the heartbeat's timing on a fake clock, the bar on
a terminal, ``--quiet``, and the "wrote" line of every command that writes a file."""

import argparse
import io
import re
import time
from pathlib import Path

import pytest

from diffgait import _progress
from diffgait.cli import build_parser, main


class _Clock:
    """A clock that moves only when told."""

    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


class _Stream(io.StringIO):
    def __init__(self, tty: bool):
        super().__init__()
        self.tty = tty

    def isatty(self):
        return self.tty


def _beats(text: str, command: str) -> list[str]:
    return [line for line in text.splitlines() if line.startswith(f"diffgait {command}: ")]


def test_the_heartbeat_waits_an_interval_then_says_the_count_the_time_and_what_is_left():
    clock, out = _Clock(), _Stream(tty=False)
    p = _progress.Progress("plan", stream=out, clock=clock, interval=15.0, ticker=False)
    p(0, 300)  # the loop starts (its first chunk compiles)
    clock.t += 14.9
    p(10, 300)
    assert out.getvalue() == ""  # nothing before an interval has passed
    clock.t += 0.2  # 15.1 s in: the first line
    p(20, 300)
    assert out.getvalue() == "diffgait plan: 20 of 300 steps (7 %), 15 s elapsed, about 4 min left\n"
    # the pace since the first report: 20 steps in 15.1 s, 280 to go -> 211 s
    assert p.left(clock.t) == pytest.approx(15.1 / 20 * 280)
    clock.t += 10.0
    p(150, 300)
    p.tick()
    assert len(_beats(out.getvalue(), "plan")) == 1  # the next one an interval after the first, not before
    clock.t += 5.0
    p.tick()  # no report since: the ticker's line, the count as last reported
    lines = _beats(out.getvalue(), "plan")
    assert len(lines) == 2 and lines[1].startswith("diffgait plan: 150 of 300 steps (50 %), 30 s elapsed, about ")
    assert p.left(clock.t) == pytest.approx(30.1 / 150 * 150)
    p.close()
    assert out.getvalue().splitlines()[-1] == "diffgait plan: done, 30 s in all"


def test_a_run_shorter_than_the_interval_says_nothing_and_a_failed_one_no_last_line():
    clock, out = _Clock(), _Stream(tty=False)
    with _progress.Progress("sweep", unit="points", stream=out, clock=clock, interval=15.0, ticker=False) as p:
        p(0, 1000)
        clock.t += 14.0
        p(1000, 1000)
    assert out.getvalue() == ""
    with pytest.raises(KeyboardInterrupt):
        with _progress.Progress("sweep", unit="points", stream=out, clock=clock, interval=15.0, ticker=False) as p:
            p(0, 1000)
            clock.t += 16.0
            p(500, 1000)
            raise KeyboardInterrupt
    assert out.getvalue().splitlines() == ["diffgait sweep: 500 of 1,000 points (50 %), 16 s elapsed, about 16 s left"]


def test_parts_stages_and_bounds_are_said_as_such():
    clock, out = _Clock(), _Stream(tty=False)
    p = _progress.Progress("optimize", stream=out, clock=clock, interval=1.0, ticker=False)
    p.tick()
    clock.t += 1.0
    p.tick()  # before any report
    nominal = _progress.phase(p, "the nominal optimum")
    nominal(0, 200)
    clock.t += 1.0
    nominal(100, 200)  # its pace: 100 steps a second
    robust = _progress.phase(p, "the robust optimum")
    robust(0, 200)  # a new part: its pace measured afresh, none yet
    clock.t += 1.0
    robust(0, 200)
    _progress.phase(nominal, "rounding")(0, None)  # a stage: no count, no time left
    clock.t += 1.0
    p.tick()
    p(30, 60, "following route.toml", unit="s simulated", bound=True)
    clock.t += 1.0
    p(40, 60, "following route.toml", unit="s simulated", bound=True)
    assert _beats(out.getvalue(), "optimize") == [
        "diffgait optimize: starting, 1 s elapsed",
        "diffgait optimize: the nominal optimum: 100 of 200 steps (50 %), 2 s elapsed, about 1 s left",
        "diffgait optimize: the robust optimum: 0 of 200 steps (0 %), 3 s elapsed",
        "diffgait optimize: the nominal optimum: rounding: 4 s elapsed",
        "diffgait optimize: following route.toml: 40 of 60 s simulated (67 %), 5 s elapsed, at most about 2 s left",
    ]
    assert _progress.phase(None, "anything") is None


def test_quiet_says_nothing_but_warnings_and_the_files_written():
    clock = _Clock()
    for tty in (False, True):
        out = _Stream(tty=tty)
        with _progress.Progress("plan", quiet=True, stream=out, clock=clock, interval=1.0) as p:
            for k in range(5):
                clock.t += 2.0
                p(k, 5)
                p.tick()
                p.say("diffgait: waypoint 1 of 2 passed")
            p.say("diffgait: warning: a servo", always=True)
            p.wrote("a.csv", None, "b.png")
        assert out.getvalue() == "diffgait: warning: a servo\ndiffgait: wrote a.csv, b.png\n"


def test_on_a_terminal_a_bar_and_no_heartbeat_lines():
    clock, out = _Clock(), _Stream(tty=True)
    with _progress.Progress("optimize", stream=out, clock=clock, interval=1.0, ticker=False) as p:
        p(0, 40)
        clock.t += 5.0
        p(40, 40)
        p.say("diffgait: waypoint 1 of 2 passed")
        p.tick()
    text = out.getvalue()
    assert "diffgait optimize" in text and "40/40" in text and "100%" in text
    assert "diffgait: waypoint 1 of 2 passed\n" in text
    assert not re.search(r"elapsed|done, ", text)  # the bar, cleared at the end; no heartbeat, no last line


def test_the_ticker_keeps_the_heartbeat_going_while_a_chunk_runs(monkeypatch):
    monkeypatch.setattr(_progress, "TICK_S", 0.005)
    out = _Stream(tty=False)
    with _progress.Progress("suggest", stream=out, interval=0.02) as p:
        p(0, None, "evaluating candidate gaits")
        time.sleep(0.3)  # one long compiled call: no report, the ticker's lines all the same
    lines = _beats(out.getvalue(), "suggest")
    assert len(lines) >= 3 and lines[0].startswith("diffgait suggest: evaluating candidate gaits: ")
    assert lines[-1].startswith("diffgait suggest: done, ")
    n = len(out.getvalue())
    time.sleep(0.05)
    assert len(out.getvalue()) == n  # closed: the ticker has stopped


def test_wrote_names_the_files_in_one_line():
    out = _Stream(tty=False)
    _progress.wrote("plan.h", None, "fig.png", stream=out)
    _progress.wrote(None, stream=out)
    assert out.getvalue() == "diffgait: wrote plan.h, fig.png\n"


SWEEP = ["sweep", "--preset", "knifefish8", "--grid", "m=0.5:2:4", "--grid", "wavelength_mm=150:450:5",
         "--objective", "rms_angle", "--top", "3"]


def test_a_command_off_a_terminal_beats_with_the_interval_shrunk_and_quiet_says_none(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(_progress, "HEARTBEAT_S", 0.01)
    monkeypatch.setattr(_progress, "TICK_S", 0.002)
    out = tmp_path / "s.npz"
    assert main(SWEEP + ["--out", str(out)]) == 0
    err = capsys.readouterr().err
    beats = _beats(err, "sweep")
    assert len(beats) >= 2 and re.fullmatch(r"diffgait sweep: done, \d+ s in all", beats[-1]), err
    said = r"diffgait sweep: (starting|0 of 20 points \(0 %\)|20 of 20 points \(100 %\)), \d+ s elapsed"
    assert all(re.fullmatch(said, b) for b in beats[:-1]), err
    assert f"diffgait: wrote {out}, {out.with_suffix('.csv')}, {out.with_suffix('.png')}\n" in err
    for quiet in (["--quiet"], ["--no-progress"]):
        assert main(SWEEP + ["--out", str(out)] + quiet) == 0
        err = capsys.readouterr().err
        assert _beats(err, "sweep") == [] and err.endswith(f"diffgait: wrote {out}, {out.with_suffix('.csv')}, "
                                                           f"{out.with_suffix('.png')}\n"), err


PLAN = 'robot = "knifefish8"\n[[segment]]\nduration_s = 4\n[[segment]]\nduration_s = 3\nm = 1.8\n'

# the commands that write files, and a cheap run of each that writes them all: "diffgait: wrote ..." on stderr
FAST_WRITERS = {
    "gait": lambda d: (["gait", "--preset", "knifefish8", "--out", f"{d}/g.csv"], [f"{d}/g.csv"]),
    "export": lambda d: (["export", "--preset", "knifefish8", "--format", "c-header", "--out", f"{d}/gait.h"], [f"{d}/gait.h"]),
    "schedule": lambda d: (["schedule", f"{d}/plan.toml", "--out", f"{d}/plan.h", "--figure", f"{d}/plan.png"],
                           [f"{d}/plan.h", f"{d}/plan.png"]),
    "robot": lambda d: (["robot", "show", "knifefish8", "--out", f"{d}/fin.toml"], [f"{d}/fin.toml"]),
    "animate": lambda d: (["animate", "--preset", "knifefish8", "--frames", "2", "--out", f"{d}/a.gif", "--still",
                           f"{d}/a.png"], [f"{d}/a.gif", f"{d}/a.png"]),
    "sweep": lambda d: (SWEEP + ["--out", f"{d}/s.npz", "--figure", f"{d}/s.png"],
                        [f"{d}/s.npz", f"{d}/s.csv", f"{d}/s.png"]),
}
SLOW_WRITERS = {  # whole long runs: the slow set
    "optimize": lambda d: (["optimize", "--preset", "knifefish8", "--steps", "2", "--starts", "1", "--out", f"{d}/o"],
                           [f"{d}/o/{n}" for n in ("gait.csv", "gait.png", "loss.png", "result.json")]),
    "fit": lambda d: (["fit", "lamprey", "--to-preset", "knifefish8", "--out", f"{d}/f"],
                      [f"{d}/f/fit.json", f"{d}/f/fit.png", f"{d}/f/gait_knifefish8.csv"]),
    "command-map": lambda d: (["command-map", "--preset", "carangiform4", "--speeds", "2", "--turn-rates", "3",
                               "--frequencies", "2", "--out", f"{d}/map.h"], [f"{d}/map.h"]),
    "suggest": lambda d: (["suggest", "--preset", "carangiform4", "--n", "2", "--out", f"{d}/next.csv"],
                          [f"{d}/next.csv"]),
    "simulate": lambda d: (["simulate", "--schedule", f"{d}/plan.toml", "--engine", "multibody", "--figure",
                            f"{d}/path.png"], [f"{d}/path.png"]),
}
OTHER_TESTS = {  # commands whose "wrote" line a test elsewhere here checks (their inputs take building)
    "calibrate": "test_calibrate_says_what_it_wrote",
    "plan": "test_plan_says_what_it_wrote",
}
OUTPUT_OPTIONS = ("--out", "--figure", "--animate", "--mjcf", "--still")


def _writing_commands() -> set:
    """Every command (or a sub-command's parent) with an option that names a file or folder it writes."""
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    found = set()
    for name, p in sub.choices.items():
        parsers = [p] + [q for a in p._actions if isinstance(a, argparse._SubParsersAction) for q in a.choices.values()]
        if any(opt in OUTPUT_OPTIONS for q in parsers for a in q._actions for opt in a.option_strings):
            found.add(name)
    return found


def test_every_writing_command_has_its_wrote_line_checked():
    covered = set(FAST_WRITERS) | set(SLOW_WRITERS) | set(OTHER_TESTS)
    assert _writing_commands() == covered
    assert all(name in globals() for name in OTHER_TESTS.values())


def _check_wrote(command, table, tmp_path, capsys):
    (tmp_path / "plan.toml").write_text(PLAN)
    argv, files = table[command](tmp_path)
    assert main(argv) == 0
    err = capsys.readouterr().err
    said = [line for line in err.splitlines() if line.startswith("diffgait: wrote ")]
    assert said, err
    named = [f for line in said for f in line.removeprefix("diffgait: wrote ").split(", ")]
    assert sorted(named) == sorted(files), err  # each file once, and only those
    assert all(Path(f).stat().st_size > 0 for f in files)


@pytest.mark.parametrize("command", sorted(FAST_WRITERS))
def test_a_command_that_writes_says_which(command, tmp_path, capsys):
    _check_wrote(command, FAST_WRITERS, tmp_path, capsys)


@pytest.mark.slow
@pytest.mark.parametrize("command", sorted(SLOW_WRITERS))
def test_a_long_command_that_writes_says_which(command, tmp_path, capsys):
    _check_wrote(command, SLOW_WRITERS, tmp_path, capsys)


@pytest.mark.slow
def test_calibrate_says_what_it_wrote(tmp_path, capsys):
    csv = tmp_path / "trials.csv"
    csv.write_text("frequency_hz,wavelength_mm,m,speed_m_s\n1.0,280,1.0,0.12\n1.2,280,1.5,0.15\n0.8,200,1.0,0.09\n"
                   "1.0,400,1.2,0.13\n")
    out, fig = tmp_path / "cal.toml", tmp_path / "cal.png"
    assert main(["calibrate", "--preset", "knifefish8", "--trials", str(csv), "--params", "drag_area_mm2",
                 "--out", str(out), "--figure", str(fig)]) == 0
    err = capsys.readouterr().err
    assert f"diffgait: wrote {out}, {fig}\n" in err and out.stat().st_size > 0 and fig.stat().st_size > 0


@pytest.mark.slow
def test_plan_says_what_it_wrote(tmp_path, capsys):
    task = tmp_path / "task.toml"
    task.write_text('robot = "carangiform4"\nsegments = 1\n[[waypoint]]\nx_mm = 300\ny_mm = 0\n')
    out = tmp_path / "p"
    code = main(["plan", str(task), "--steps", "2", "--starts", "1", "--out", str(out)])
    err = capsys.readouterr().err
    assert code in (0, 1), err  # 1: a waypoint out of reach, the files written all the same
    files = [out / "plan.toml", out / "table.csv", out / "path.png"]
    assert f"diffgait: wrote {', '.join(map(str, files))}\n" in err and all(f.stat().st_size > 0 for f in files)
