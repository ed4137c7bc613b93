"""Hostile pass 3: the one input reader (no file type or size read blind), Ctrl-C honoured at
once with nothing written after it, bounds on every position, count and coefficient at the
doors (docs/limits.md's table read back against the code), a miss that is always a number,
plan's checks up front and its Ctrl-C hint, argparse errors in one line, output paths tried."""

import importlib
import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import _cli
from diffgait import _bounds, _interrupt, _io, follow, planner, robots, trials
from diffgait.cli import _resume_hint, build_parser, main

ROOT = Path(__file__).resolve().parents[1]
_run, _one_line = _cli.run, _cli.one_line
TASK = 'robot = "carangiform4"\nsegments = 1\n[[waypoint]]\nx_mm = 600\ny_mm = 100\n'
ROUTE = 'robot = "carangiform4"\n[[waypoint]]\nx_mm = 600\ny_mm = 0\n'


class _NoHang:
    """Fail the test (not hang it) if the block takes longer than ``seconds``: a reader that
    opened a named pipe to read would wait for a writer for ever."""

    def __init__(self, seconds=20):
        self.seconds = seconds

    def __enter__(self):
        def hung(*_):
            raise TimeoutError("reading a named pipe hung")

        self.old = signal.signal(signal.SIGALRM, hung)
        signal.alarm(self.seconds)

    def __exit__(self, *exc):
        signal.alarm(0)
        signal.signal(signal.SIGALRM, self.old)


# ----------------------------------------------------------------------------- 2, 3: one reader


def _doors(tmp_path, bad):
    """Every command-line door that reads a TOML or JSON file, with ``bad`` in its place."""
    (tmp_path / "task.toml").write_text(TASK)
    (tmp_path / "route.toml").write_text(ROUTE)
    return [
        ["plan", bad],
        ["plan", str(tmp_path / "task.toml"), "--from", bad],
        ["schedule", bad],
        ["simulate", "--schedule", bad],
        ["simulate", "--follow", bad],
        ["simulate", "--follow", str(tmp_path / "route.toml"), "--engine", "multibody", "--map", bad],
        ["optimize", "--config", bad],
        ["calibrate", "--preset", "carangiform4", "--trials", bad, "--out", str(tmp_path / "c.toml")],
        ["suggest", "--preset", "carangiform4", "--trials", bad],
        ["evaluate", "--robot", bad],
        ["fit", bad],
    ]


@pytest.mark.parametrize("kind", ["/dev/zero", "fifo", "folder"])
def test_every_reader_refuses_a_device_a_pipe_or_a_folder_in_one_line_without_reading(kind, tmp_path, capsys):
    """``/dev/zero`` (read blind: 23 GB then the kernel's kill, or a MemoryError), a named pipe
    nobody writes to (opened to read: a hang for ever) and a folder, as each input: one line, exit 2."""
    if kind == "fifo":
        bad = str(tmp_path / "pipe.toml")
        os.mkfifo(bad)
    elif kind == "folder":
        bad = str(tmp_path / "dir.toml")
        os.mkdir(bad)
    else:
        bad = "/dev/zero"
    said = {"fifo": "is not a regular file", "/dev/zero": "is not a regular file", "folder": "is a folder"}[kind]
    for argv in _doors(tmp_path, bad):
        with _NoHang():
            code, _, err = _run(capsys, *argv)
        _one_line(code, err, said)
        assert bad in err, (argv, err)
    assert not (tmp_path / "c.toml").exists()


def test_a_file_over_its_size_is_refused_before_it_is_read(tmp_path, capsys, monkeypatch):
    big = tmp_path / "task.toml"
    big.write_text(TASK + "#" * _bounds.MAX_TOML_BYTES)
    code, _, err = _run(capsys, "plan", str(big))
    _one_line(code, err, "is larger than 1024 KiB")
    reads = []
    real = os.read
    monkeypatch.setattr(os, "read", lambda fd, n: reads.append(n) or real(fd, n))
    big.rename(tmp_path / "job.toml")
    with pytest.raises(ValueError, match=r"config .*job.toml is larger than 1024 KiB"):
        _io.read_toml(tmp_path / "job.toml", "config")
    assert reads == []  # refused by its size, not a byte read
    (tmp_path / "map.json").write_bytes(b" " * (_bounds.MAX_DATA_BYTES + 1))
    with pytest.raises(ValueError, match=r"--map .*map.json is larger than 64 MiB"):
        _io.read_json(tmp_path / "map.json", "--map")
    assert reads == []


def test_the_reader_reads_what_it_is_given():
    """Under the bound: the bytes, whole (a regular file), a byte-order mark dropped from text."""
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "x.toml"
        p.write_bytes(b"\xef\xbb\xbfa = 1\n")
        assert _io.read_input(p, "x") == b"\xef\xbb\xbfa = 1\n"
        assert _io.read_toml(p, "task") == ({"a": 1}, f"task {p}")
        (Path(d) / "m.json").write_text('{"b": [1, 2]}')
        assert _io.read_json(Path(d) / "m.json", "--map") == {"b": [1, 2]}


def test_no_module_reads_a_toml_or_json_input_but_through_the_reader():
    """``grep`` as a test: TOML and JSON files are parsed from ``_io``'s reader alone (the robot
    loader parses the text its reader returns; a checkpoint, a sweep's parts and a cache read files
    the package wrote itself)."""
    own = {"_io.py", "robots.py", "sweep_run.py", "optimize.py", "_aot.py"}
    found = []
    for path in sorted((ROOT / "diffgait").rglob("*.py")):
        text = path.read_text(encoding="utf-8")
        for pattern in (r"tomllib\.load\(", r"json\.load\(", r"json\.loads\([^)]*read_text",
                        r"\.read_text\(.*\n.*json"):
            if re.search(pattern, text) and path.name not in own:
                found.append(f"{path.relative_to(ROOT)}: {pattern}")
    assert found == []


# ----------------------------------------------------------------------------- 1: Ctrl-C


def test_a_swallowed_ctrl_c_is_raised_again_and_nothing_is_written_after_it(tmp_path, monkeypatch):
    """The watchdog raises a Ctrl-C that something swallowed again (as XLA's gc callback does),
    within ``REPEAT_S``; every atomic write refuses after it, the old file kept whole."""
    monkeypatch.setattr(_interrupt, "STUCK_S", 60.0)  # this test claims it; never end the test process
    out = tmp_path / "out.csv"
    out.write_text("old\n")
    _interrupt.install("diffgait: interrupted; test")
    try:
        try:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(1.0)
        except KeyboardInterrupt:
            pass  # swallowed
        assert _interrupt.requested()
        with pytest.raises(KeyboardInterrupt):
            _io.atomic_write_text(out, "new\n")
        t0 = time.monotonic()
        with pytest.raises(KeyboardInterrupt):
            while time.monotonic() - t0 < 30:  # Python running: the repeat lands within REPEAT_S
                time.sleep(0.01)
        assert _interrupt.claim()
    finally:
        _interrupt.uninstall()
    assert out.read_text() == "old\n" and os.listdir(tmp_path) == ["out.csv"]  # no temporary left
    _io.atomic_write_text(out, "new\n")  # the command over, writes are the library's again
    assert out.read_text() == "new\n"


def _interrupt_at(argv, delay, cwd):
    """Start ``diffgait ARGV`` (the program), SIGINT it after ``delay`` s; (status, stdout, stderr,
    seconds from the signal to the exit)."""
    proc = subprocess.Popen([sys.executable, "-m", "diffgait"] + argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, cwd=cwd)
    time.sleep(delay)
    t0 = time.monotonic()
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    return proc.returncode, out, err, time.monotonic() - t0


@pytest.mark.slow
@pytest.mark.parametrize("command", ["suggest", "calibrate"])
def test_ctrl_c_under_load_ends_at_once_and_writes_nothing(command, tmp_path):
    """Ctrl-C at several instants of a long command (the compiles, the solves): every time exit
    130, one line, no "wrote", the --out file from before untouched, within a few seconds. Before
    this, about one in four was swallowed and the run went on, overwrote --out and said so."""
    out = tmp_path / ("plan.csv" if command == "suggest" else "cal.toml")
    if command == "suggest":
        argv = ["suggest", "--preset", "carangiform4", "--n", "8", "--out", str(out), "--quiet"]
    else:  # a trials file of the shipped template's gaits, rehearsed by nobody: its values are made up
        rows = ["trial,frequency_hz,wavelength_mm,envelope_scale,speed_m_s"]
        rows += [f"t{i},{0.75 + 0.25 * (i % 3)},{350 + 25 * i},{0.8 + 0.025 * i},{0.05 + 0.01 * i}" for i in range(8)]
        (tmp_path / "trials.csv").write_text("\n".join(rows) + "\n")
        argv = ["calibrate", "--preset", "carangiform4", "--trials", str(tmp_path / "trials.csv"), "--out", str(out),
                "--quiet"]  # no heartbeat: the one line is the interrupt's
    # the instants: fractions of the command's own run here (warm), so that a fast machine's run
    # is still interrupted, not over before the signal (fixed delays of 4-16 s missed a 10 s run)
    out.write_text("old\n")
    t0 = time.monotonic()
    full = subprocess.run([sys.executable, "-m", "diffgait"] + argv, capture_output=True, text=True, cwd=tmp_path,
                          timeout=600)
    seconds = time.monotonic() - t0
    assert full.returncode == 0, full.stderr
    working = 0
    for delay in (0.5 * seconds, 0.57 * seconds, 0.63 * seconds, 0.7 * seconds):  # past the imports, before the end
        out.write_text("old\n")
        code, stdout, err, after = _interrupt_at(argv, delay, tmp_path)
        lines = [line for line in err.splitlines() if line.strip()]
        assert code == 130, (delay, err)
        assert len(lines) == 1 and lines[0].startswith("diffgait: interrupted"), (delay, err)  # or "while starting"
        assert "wrote" not in stdout + err and "Exception ignored" not in err, (delay, err)
        assert out.read_text() == "old\n", delay
        assert after < 30, (delay, after)  # ended, not run on (bounded well above STUCK_S for a loaded machine)
        assert sorted(os.listdir(tmp_path)) == sorted(["trials.csv", out.name] if command == "calibrate" else
                                                      [out.name])  # no temporary left
        working += lines[0].startswith("diffgait: interrupted; ")
    assert working >= 2  # most of them hit the command at work, not its imports


@pytest.mark.slow
def test_ctrl_c_on_plan_names_only_a_plan_this_run_kept(tmp_path):
    """plan --out DIR with an older plan.toml there: Ctrl-C before the first checkpoint says this
    run saved nothing and that the file there is an earlier run's (not "the best plan so far");
    with a new DIR, no empty folder is left."""
    (tmp_path / "task.toml").write_text(TASK)
    old = tmp_path / "old"
    old.mkdir()
    (old / "plan.toml").write_text("# an earlier run's\n")
    code, _, err, _ = _interrupt_at(["plan", "task.toml", "--out", "old"], 4.0, tmp_path)
    assert code == 130 and len(err.strip().splitlines()) == 1, err
    assert "saved nothing in old" in err and "earlier run's" in err and "best plan so far" not in err
    assert (old / "plan.toml").read_text() == "# an earlier run's\n" and os.listdir(old) == ["plan.toml"]
    code, _, err, _ = _interrupt_at(["plan", "task.toml", "--out", "new"], 4.0, tmp_path)
    assert code == 130 and "saved nothing in new" in err and "earlier" not in err, err
    assert not (tmp_path / "new").exists()


def test_the_plan_hint_is_true_each_way(tmp_path):
    """No --out: give one. --out, nothing kept yet: this run saved nothing there (an older plan.toml
    named as an earlier run's). A plan this run kept: go on from it."""
    out = tmp_path / "o"
    argv = ["plan", "t.toml", "--out", str(out)]
    args = build_parser().parse_args(argv)
    assert "give --out DIR" in _resume_hint(build_parser().parse_args(["plan", "t.toml"]), ["plan", "t.toml"])
    hint = _resume_hint(args, argv)
    assert f"saved nothing in {out}" in hint and "earlier" not in hint and "give --out" not in hint
    out.mkdir()
    (out / "plan.toml").write_text("# old\n")
    hint = _resume_hint(args, argv)
    assert "the plan.toml there is an earlier run's" in hint and "best plan so far" not in hint
    args.plan_kept = str(out / "plan.toml")
    assert _resume_hint(args, argv).startswith(f"the best plan so far is in {out / 'plan.toml'}")


def test_a_command_interrupted_after_a_write_names_the_file_it_wrote():
    args = build_parser().parse_args(["suggest", "--preset", "carangiform4"])
    assert _resume_hint(args, ["suggest"]) == "nothing was written"
    assert "it had written plan.csv" in _resume_hint(args, ["suggest"], ["plan.csv"])


# ----------------------------------------------------------------------------- 4, 5: coefficients


KF = robots.dump(robots.get_preset("knifefish8"))


def _with(text, key, value):
    return re.sub(rf"^{key} = .*$", f"{key} = {value}", text, count=1, flags=re.M)


@pytest.mark.parametrize("key,value", [("hull_yaw_drag_arm_mm", "1e120"), ("hull_sway_drag_area_mm2", "1e300"),
                                       ("hull_added_mass_sway_kg", "1e300")])
def test_an_absurd_hull_is_refused_by_the_loader_and_robot_check(key, value, tmp_path, capsys):
    """The values that gave OverflowError and TypeError tracebacks in evaluate and simulate."""
    path = tmp_path / "r.toml"
    path.write_text(_with(KF, key, value))
    code, _, err = _run(capsys, "robot", "check", str(path))
    _one_line(code, err, f"[hydro] {key} = {float(value):g} is beyond any swimming robot; give at most "
                         f"{_bounds.HYDRO_MAX[key]:g}")
    code, _, err = _run(capsys, "simulate", "--engine", "multibody", "--robot", str(path), "--json")
    _one_line(code, err, "is beyond any swimming robot")


def test_every_coefficient_has_its_bound_and_the_bound_itself_loads():
    """Every [hydro] number the loader takes as a coefficient (> 0 or >= 0) has a row in
    ``_bounds.HYDRO_MAX`` (a new key adds one); at the bound it loads, just past it it is refused."""
    keys = [k for k in robots.dump(robots.get_preset("knifefish8")).split("[hydro]")[1].split("[")[0].splitlines()
            if " = " in k]
    hydro_keys = {k.split(" = ")[0].strip() for k in keys}
    serial = {k.split(" = ")[0].strip() for k in robots.dump(robots.get_preset("carangiform4")).split("[hydro]")[1]
              .split("[")[0].splitlines() if " = " in k}
    positions = {"tail_span_mm", "nominal_speed_m_s", "hull_trailing_edge_mm", "hull_lateral_centre_mm"}
    assert (hydro_keys | serial) - positions <= set(_bounds.HYDRO_MAX), (hydro_keys | serial) - set(_bounds.HYDRO_MAX)
    for key, top in _bounds.HYDRO_MAX.items():
        base = robots.dump(robots.get_preset("carangiform4" if key.startswith("multibody_") else "knifefish8"))
        assert f"\n{key} = " in base, key
        robots.loads(_with(base, key, repr(top)), "r.toml")
        with pytest.raises(ValueError, match=rf"\[hydro\] {key} = .* is beyond any swimming robot"):
            robots.loads(_with(base, key, repr(top * 1.01)), "r.toml")


@pytest.mark.slow
def test_a_fin_robot_at_each_hull_bound_swims_or_says_why_without_a_traceback(tmp_path):
    """``simulate --engine multibody`` on knifefish8 with each hull coefficient at its largest: exit 0,
    no traceback, standard JSON (the speed a number, or null with a warning said)."""
    for key in [k for k in _bounds.HYDRO_MAX if k.startswith("hull_")]:
        path = tmp_path / f"{key}.toml"
        path.write_text(_with(KF, key, repr(_bounds.HYDRO_MAX[key])))
        r = subprocess.run([sys.executable, "-m", "diffgait", "simulate", "--engine", "multibody", "--robot", str(path),
                            "--json"], capture_output=True, text=True, timeout=300)
        assert r.returncode == 0 and "Traceback" not in r.stderr, (key, r.stderr)
        doc = json.loads(r.stdout)
        assert doc["speed_m_s"] is not None or "warning" in r.stderr, key


def _calibrated(**change):
    table = {"model": '"fin"', "fin_hull": f'"{trials.FIN_HULL}"', "parameters": '["fin_normal_coefficient"]',
             "values": "[1.5]",
             "log_covariance": "[0.0004]", "trials": "6", "dof": "5", "residual_sd_log_speed": "0.05",
             "source": '"t.csv"', "source_sha256": '"' + "a" * 64 + '"'}
    table.update(change)
    return KF + "\n[calibration]\n" + "".join(f"{k} = {v}\n" for k, v in table.items())


@pytest.mark.parametrize("key,value,message", [
    ("log_covariance", "[1e300]",
     r"log_covariance holds 1e\+300; a variance of a coefficient's natural log is at most 25"),
    ("log_covariance", "[25.5]", r"log_covariance holds 25.5"),
    ("residual_sd_log_speed", "1e300", r"residual_sd_log_speed = 1e\+300 must be a finite number from 0 to 5"),
])
def test_an_absurd_calibration_is_refused_by_the_loader(key, value, message, tmp_path, capsys):
    """The values that passed the loader, then crashed evaluate and suggest (OverflowError)."""
    with pytest.raises(ValueError, match=message):
        robots.loads(_calibrated(**{key: value}), "r.toml")
    robots.loads(_calibrated(log_covariance=f"[{_bounds.CALIBRATION_MAX['log_covariance']}]",
                             residual_sd_log_speed=str(_bounds.CALIBRATION_MAX["residual_sd_log"])), "r.toml")
    (tmp_path / "r.toml").write_text(_calibrated(**{key: value}))
    for argv in (["evaluate", "--robot", str(tmp_path / "r.toml")], ["suggest", "--robot", str(tmp_path / "r.toml")]):
        code, _, err = _run(capsys, *argv)
        _one_line(code, err, "[calibration]")


# ----------------------------------------------------------------------------- 6, 7: positions, counts, misses


@pytest.mark.parametrize("value", ["1e300", "1e7", "-1000001"])
def test_a_position_past_a_kilometre_is_refused_in_a_task_and_a_route(value, tmp_path, capsys):
    """A waypoint or a start at 1e300 mm gave overflow warnings, 300-digit numbers and files with
    null losses, exit 0."""
    cases = [("plan", TASK.replace("x_mm = 600", f"x_mm = {value}"), "waypoint 1: x_mm"),
             ("plan", TASK + f"[start]\ny_mm = {value}\n", "[start]: y_mm"),
             ("follow", ROUTE.replace("y_mm = 0", f"y_mm = {value}"), "waypoint 1: y_mm"),
             ("follow", ROUTE.replace("y_mm = 0", f"y_mm = 0\nradius_mm = {value}"), "waypoint 1: radius_mm"),
             ("follow", f"lookahead_mm = {value}\n" + ROUTE, "lookahead_mm")]
    for command, text, where in cases:
        (tmp_path / "f.toml").write_text(text)
        argv = (["plan", str(tmp_path / "f.toml"), "--out", str(tmp_path / "o")] if command == "plan" else
                ["simulate", "--follow", str(tmp_path / "f.toml"), "--engine", "multibody"])
        code, out, err = _run(capsys, *argv)
        _one_line(code, err, f"{where} = {float(value):.6g} mm is beyond the 1e+06 mm")
        assert out == "" and not (tmp_path / "o").exists()
    task = planner.task_from_dict({"robot": "carangiform4", "segments": 1, "start": {"x_mm": -1e6},
                                   "waypoint": [{"x_mm": 1e6, "y_mm": -1e6}]})  # the bound itself is a position
    assert task.waypoints[0].x == 1e3 and task.start[0] == -1e3


def test_a_route_takes_as_many_waypoints_as_a_task(capsys):
    many = [{"x_mm": 100.0 * (i + 1), "y_mm": 0.0} for i in range(_bounds.MAX_WAYPOINTS + 1)]
    assert planner.MAX_WAYPOINTS == _bounds.MAX_WAYPOINTS
    with pytest.raises(ValueError, match=r"33 waypoints; at most 32"):
        follow.route_from_dict({"robot": "carangiform4", "waypoint": many})
    with pytest.raises(ValueError, match=r"33 waypoints; at most 32"):
        planner.task_from_dict({"robot": "carangiform4", "segments": 1, "waypoint": many})
    assert len(follow.route_from_dict({"robot": "carangiform4", "waypoint": many[:-1]}).waypoints) == 32
    with pytest.raises(ValueError, match=r"speed_m_s = 1e\+300 must be > 0 \(forward\) and at most 20"):
        follow.route_from_dict({"robot": "carangiform4", "waypoint": [{"x_mm": 100, "y_mm": 0, "speed_m_s": 1e300}]})


def test_a_waypoint_never_reached_has_a_miss_that_is_a_number():
    """A run that ends before the second leg begins: the second waypoint's miss is its closest
    approach over the whole run (from the path itself), a number, not nan (JSON null)."""
    from test_follow import _toy_map, _Unicycle

    route = follow.route_from_dict({"robot": "carangiform4", "waypoint": [
        {"x_mm": 3000, "y_mm": 0}, {"x_mm": 3000, "y_mm": 3000}]})
    run = follow.follow_route(route, _toy_map(), lambda: _Unicycle(), seconds=8.0)
    assert np.all(np.isnan(run.reached))  # neither reached in 8 s at 0.2 m/s
    assert np.all(np.isfinite(run.miss))
    closest = np.min(np.hypot(run.x - 3.0, run.y - 3.0))
    assert run.miss[1] == pytest.approx(closest) and run.miss[1] > 2.0


def test_simulate_follow_says_not_reached_and_gives_the_miss(tmp_path, capsys):
    from diffgait import commandmap
    from test_follow import _toy_map

    (tmp_path / "map.json").write_text(json.dumps(commandmap.to_json(_toy_map())), encoding="utf-8")
    (tmp_path / "r.toml").write_text(ROUTE + "[[waypoint]]\nx_mm = 600\ny_mm = 2000\n")
    argv = ["simulate", "--follow", str(tmp_path / "r.toml"), "--engine", "multibody", "--map",
            str(tmp_path / "map.json"), "--seconds", "1"]
    code, out, _ = _run(capsys, *argv, "--json")
    doc = json.loads(out)
    assert code == 0 and [w["reached"] for w in doc["waypoints"]] == [False, False]
    assert all(isinstance(w["miss_mm"], float) and w["miss_mm"] > 0 for w in doc["waypoints"])
    code, out, _ = _run(capsys, *argv)
    assert "nan" not in out and out.count("not reached") == 2


# ----------------------------------------------------------------------------- 9: plan checks up front


def test_plan_refuses_a_robot_without_section_widths_at_once(tmp_path, capsys):
    """paper-serial's chain has no widths or heights: plan failed after 20 s and left an empty
    folder; simulate --follow refused it at once. Now plan does too."""
    (tmp_path / "task.toml").write_text(TASK.replace("carangiform4", "paper-serial"))
    t0 = time.perf_counter()
    code, _, err = _run(capsys, "plan", str(tmp_path / "task.toml"), "--out", str(tmp_path / "o"))
    _one_line(code, err, "robot 'paper-serial' has no free-swimming serial body")
    assert not (tmp_path / "o").exists() and time.perf_counter() - t0 < 10  # before any model is built


# ----------------------------------------------------------------------------- also: options


@pytest.mark.parametrize("argv,message", [
    (["plan"], "diffgait: error: plan: the following arguments are required: TASK.toml; see 'diffgait plan --help'"),
    (["gait", "--preset", "knifefish8", "--steps", "3"], "diffgait: error: gait: unrecognized arguments: --steps 3"),
    (["plan", "t.toml", "--steps", "many"], "diffgait: error: plan: argument --steps: invalid int value: 'many'"),
    (["gait", "--preset", "knifefish8", "--angle", "odd"], "diffgait: error: gait: argument --angle: invalid choice"),
    (["bogus"], "diffgait: error: argument COMMAND: invalid choice: 'bogus'"),
])
def test_an_argparse_error_is_one_line(argv, message, capsys):
    with pytest.raises(SystemExit) as e:
        main(argv)
    err = capsys.readouterr().err
    assert e.value.code == 2 and err.count("\n") == 1 and err.startswith(message), err
    assert "usage:" not in err


def test_a_list_option_may_start_with_a_minus_sign(capsys):
    code, out, err = _run(capsys, "gait", "--preset", "knifefish8", "--bias-deg", "-5,0,0,0,0,0,0,0", "--cycles", "1")
    assert code == 0, err
    first = out.splitlines()[1].split(",")
    assert float(first[1]) == pytest.approx(-5.0)  # ray 1 at t = 0: the wave's sin(0) = 0 plus the bias
    code, _, err = _run(capsys, "simulate", "--preset", "carangiform4", "--engine", "mujoco", "--seconds", "-1e3")
    _one_line(code, err, "seconds")  # read as the value (-1e3), refused by the option's own check


@pytest.mark.parametrize("preset", ["carangiform4", "knifefish8"])
def test_simulate_multibody_refuses_seconds_it_would_ignore(preset, capsys):
    code, _, err = _run(capsys, "simulate", "--preset", preset, "--engine", "multibody", "--seconds", "-1")
    _one_line(code, err, "--seconds")
    assert "takes no --seconds" in err


@pytest.mark.parametrize("argv", [["gait", "--preset", "knifefish8", "--out", "/proc/x.csv"],
                                  ["plan", "t.toml", "--out", "/proc/x"]])
def test_an_output_path_is_tried_before_the_work(argv, tmp_path, capsys):
    """/proc says it is writable (os.access) and then refuses every file: tried up front now."""
    (tmp_path / "t.toml").write_text(TASK)
    argv = [str(tmp_path / a) if a == "t.toml" else a for a in argv]
    code, _, err = _run(capsys, *argv)
    _one_line(code, err, "no file can be created in /proc")


# ----------------------------------------------------------------------------- the table


def _number(cell):
    return float(cell.replace(",", ""))


def test_the_docs_table_is_the_code_s_bounds():
    """docs/limits.md states each bound once; its rows are ``_bounds.TABLE`` and the constants it
    names, value for value."""
    text = (ROOT / "docs" / "limits.md").read_text(encoding="utf-8")
    first = text.split("| what | at most | unit |\n", 1)[1].split("\n\n", 1)[0].splitlines()[1:]
    rows = [[c.strip() for c in line.strip("|").split("|")] for line in first]
    assert [(w, u) for w, _, u in rows] == [(w, u) for w, _, u in _bounds.TABLE]
    assert [_number(v) for _, v, _ in rows] == [float(v) for _, v, _ in _bounds.TABLE]
    second = text.split("| what | at most | unit | constant |\n", 1)[1].split("\n\n", 1)[0].splitlines()[1:]
    assert len(second) >= 8
    for line in second:
        what, value, unit, constant = [c.strip() for c in line.strip("|").split("|")]
        module, name = constant.strip("`").split(".")
        assert _number(value) == float(getattr(importlib.import_module(f"diffgait.{module}"), name)), constant
    assert "docs/limits.md" in (ROOT / "README.md").read_text(encoding="utf-8")
