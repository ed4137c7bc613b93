"""Hostile input, as a new user might give it: each case ends in one clear line (exit 2) before
any work, or a stated warning, never a crash, a hang, a silent absurdity or a lost file."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from diffgait import _budget, sweep, sweep_run
from diffgait.cli import main

ROOT = Path(__file__).resolve().parents[1]


def _err(capsys):
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return err


@pytest.mark.parametrize("argv,message", [
    (["sweep", "--preset", "knifefish8", "--grid", "m=0.5:2:1000000000"], r"values need about .* at most about"),
    (["sweep", "--preset", "knifefish8", "--grid", "m=0.5:2:100000", "--grid", "wavelength_mm=200:400:100000"],
     r"the sweep: 10,000,000,000 points need about"),
    (["sweep", "--preset", "knifefish8", "--grid", "m=0.5:2:3", "--random", "1000000000000"], r"points need about"),
    (["fit", "lamprey", "--points", "10000000"], r"--points 10000000 must be a whole number from 3 to 1000"),
    (["fit", "lamprey", "--harmonics", "100000"], r"--harmonics 100000 must be a whole number from 1 to 64"),
    (["gait", "--preset", "knifefish8", "--harmonics", "99999999999"], r"--harmonics 99999999999 must be a whole number from 1 to 64"),
    (["optimize", "--starts", "100000"], r"starts = 100000 must be a whole number from 1 to 256"),
    (["optimize", "--steps", "1000000000000"], r"steps = 1000000000000 must be a whole number from 0 to 10,000,000"),
    (["export", "--preset", "manta", "--center-deg", "1e300"], r"centre 1e\+300 deg must be a servo angle in \[-360, 360\]"),
    (["export", "--preset", "manta", "--center-deg", "40000"], r"centre 40000 deg must be a servo angle"),
    (["export", "--preset", "manta", "--resolution-deg", "1e-9"], r"finer than 0.0001 deg"),
    (["evaluate", "--preset", "knifefish8", "--speed", "1e9"], r"speed = 1e\+09 m/s is beyond any swimming robot"),
    (["gait", "--preset", "knifefish8", "--wavelength", "1e-9"], r"shorter than two ray spacings \(80 mm\)"),
    (["gait", "--preset", "knifefish8", "--out", "/nonexistent/x.csv"], r"the folder /nonexistent does not exist"),
    (["sweep", "--preset", "knifefish8", "--grid", "m=1", "--figure", "/nonexistent/x.png"], r"/nonexistent does not exist"),
])
def test_refused_before_work_in_one_line(argv, message, capsys):
    t0 = time.perf_counter()
    assert main(argv) == 2
    err = _err(capsys)
    assert err.count("\n") == 1 and err.startswith("diffgait: error: ")
    import re

    assert re.search(message, err), err
    assert time.perf_counter() - t0 < 60  # refused up front, not after the work
    assert not Path("/nonexistent").exists()


def test_toml_sizes_and_speeds_are_refused(tmp_path, capsys):
    for line, message in (("samples = 100000000", "samples = 100000000 must be a whole number from 8 to 4,096"),
                          ("speed_m_s = 1e9", "speed_m_s: speed = 1e+09 m/s is beyond any swimming robot")):
        (tmp_path / "job.toml").write_text(line + "\n")
        assert main(["optimize", "--config", str(tmp_path / "job.toml")]) == 2
        assert message in _err(capsys)


def test_memory_check_says_what_fits():
    with pytest.raises(ValueError, match=r"at most about [\d,]+ points fit"):
        _budget.check_memory("x", 10**15, 8)
    _budget.check_memory("x", 1000, 8)  # small plans pass


def test_absurd_physics_is_warned_about(capsys):
    assert main(["evaluate", "--preset", "knifefish8", "--frequency", "1000", "--self-propelled", "--json"]) == 0
    out = capsys.readouterr()
    assert "no servo plays it" in out.err and "body lengths per second" in out.err
    doc = json.loads(out.out)
    assert len(doc["warnings"]) == 2
    assert main(["evaluate", "--preset", "knifefish8", "--speed", "-1", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["efficiency"] is None and "against its own thrust" in doc["note"]


def test_chunk_is_capped_at_the_points(tmp_path, capsys):
    out = tmp_path / "s.npz"
    t0 = time.perf_counter()
    assert main(["sweep", "--preset", "knifefish8", "--grid", "m=0.5:2:3", "--chunk", "1000000000",
                 "--out", str(out)]) == 0
    assert time.perf_counter() - t0 < 120
    assert "3 points" in capsys.readouterr().out


def test_truncated_parts_are_recomputed_and_a_truncated_result_is_one_line(tmp_path, capsys):
    out = tmp_path / "s.npz"
    args = ["sweep", "--preset", "knifefish8", "--grid", "m=0.5:2:600", "--chunk", "512", "--out", str(out)]
    space = sweep.make_space("knifefish8", ["m=0.5:2:600"])
    obj = sweep.make_objective("rms_angle", "knifefish8")
    stop = {"n": 0}

    def kill_after_first(k):
        stop["n"] += 1
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        sweep_run.run_sweep(space, obj, out=out, chunk_size=512, on_chunk=kill_after_first)
    part = sorted((tmp_path / "s.npz.parts").glob("chunk_*.npz"))[0]
    part.write_bytes(part.read_bytes()[:100])  # truncated, as by a crash mid-write of another tool
    res = sweep_run.run_sweep(space, obj, out=out, chunk_size=512, resume=True)
    assert set(res.computed) == {0, 1}  # the unreadable part was computed again
    out.write_bytes(out.read_bytes()[:200])
    with pytest.raises(ValueError, match="is not a readable sweep result"):
        sweep_run.load_result(out)
    assert main(args[:-2] + ["--objective", "rms_angle", "--out", str(out), "--resume"]) == 2
    assert "not a readable sweep result" in _err(capsys)


def test_a_second_writer_is_refused(tmp_path):
    out = tmp_path / "s.npz"
    parts = sweep_run._parts_dir(out)
    lock = sweep_run._lock(parts)
    try:
        with pytest.raises(ValueError, match="another diffgait sweep is writing"):
            sweep_run.run_sweep(sweep.make_space("knifefish8", ["m=1"]), sweep.make_objective("rms_angle", "knifefish8"),
                            out=out)
    finally:
        lock.close()


@pytest.mark.slow
def test_json_outputs_are_standard_json(tmp_path, capsys):
    (tmp_path / "job.toml").write_text("init_scale = 1e9\nsteps = 2\nstarts = 2\n")
    assert main(["optimize", "--config", str(tmp_path / "job.toml"), "--json", "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "Infinity" not in text and "NaN" not in text
    json.loads(text, parse_constant=lambda c: pytest.fail(f"non-standard JSON constant {c}"))


def test_written_files_follow_the_umask(tmp_path):
    old = os.umask(0o022)
    try:
        assert main(["gait", "--preset", "knifefish8", "--out", str(tmp_path / "g.csv")]) == 0
    finally:
        os.umask(old)
    assert (tmp_path / "g.csv").stat().st_mode & 0o777 == 0o644


def test_small_hostile_files(tmp_path, capsys):
    (tmp_path / "garbage.json").write_bytes(b"\x89PNG\r\n\x1a\n\xff\xfe")
    assert main(["sweep", "--preset", "knifefish8", "--grid", "m=1", "--objective", f"fit:{tmp_path / 'garbage.json'}",
                 "--out", str(tmp_path / "s.npz")]) == 2
    err = _err(capsys)
    assert "garbage.json" in err and "not a text file" in err
    np.save(tmp_path / "swapped.npy", np.zeros((20, 100, 2)))
    assert main(["fit", str(tmp_path / "swapped.npy"), "--fps", "50"]) == 2
    assert "more points (100) than frames (20)" in _err(capsys)
    bad = tmp_path / "locked"
    bad.mkdir()
    bad.chmod(0o500)
    try:
        if not os.access(bad, os.W_OK):  # (root ignores the mode)
            assert main(["gait", "--preset", "knifefish8", "--out", str(bad / "g.csv")]) == 2
            assert ".tmp" not in _err(capsys)
    finally:
        bad.chmod(0o700)


@pytest.mark.parametrize("command", [pytest.param("optimize", marks=pytest.mark.slow), "sweep"])
def test_ctrl_c_ends_in_one_line_with_the_resume_command(command, tmp_path):
    if command == "optimize":
        argv = ["optimize", "--steps", "100000", "--checkpoint", str(tmp_path / "ck"), "--quiet"]
        ready = tmp_path / "ck" / "checkpoint.npz"
    else:
        argv = ["sweep", "--preset", "knifefish8", "--grid", "m=0.5:2:400000", "--chunk", "512",
                "--objective", "rms_angle", "--out", str(tmp_path / "s.npz")]
        ready = tmp_path / "s.npz.parts" / "manifest.json"
    code = "import sys; from diffgait.cli import main; sys.exit(main(sys.argv[1:]))"
    env = dict(os.environ)
    proc = subprocess.Popen([sys.executable, "-c", code] + argv, stderr=subprocess.PIPE, stdout=subprocess.PIPE,
                            text=True, env=env, cwd=tmp_path)
    deadline = time.time() + 240
    while not ready.exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.2)
    time.sleep(1.0)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("diffgait: interrupted; "), err
    assert "--resume" in lines[0] and "Traceback" not in err


def test_a_terminal_escape_in_a_path_is_refused_or_shown_escaped(tmp_path, capsys):
    """An output path with a control character is refused before any work; an input path with one
    is named in the error as its escape, so nothing a user typed can drive the terminal."""
    out = tmp_path / "a\x1b[31mred.csv"
    assert main(["gait", "--preset", "knifefish8", "--out", str(out)]) == 2
    err = _err(capsys)
    assert "\x1b" not in err and "\\x1b[31mred.csv" in err and "control character" in err
    assert not out.exists()
    assert main(["robot", "check", str(tmp_path / "\x1b[2Jx.toml")]) == 2
    err = _err(capsys)
    assert "\x1b" not in err and "\\x1b[2Jx.toml" in err and len(err.strip().splitlines()) == 1
