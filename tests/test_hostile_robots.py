"""Hostile robot files and gait values: each is refused in one line (exit 2) by the one validator
that owns it (the robot loader, ``Preset.gait_params``, ``robots.check_wavelength``), never a
traceback, a hang, a silent absurdity or a file that does not read back."""

import dataclasses
import json
import os
import re
import signal
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import diffgait as dg
from diffgait import robots, schedule, sweep
from diffgait.cli import main
from diffgait.robots import tomllib

ROBOTS = Path(__file__).resolve().parent / "fixtures" / "robots"
FIN = (ROBOTS / "myfin.toml").read_text()
FISH = (ROBOTS / "fish4.toml").read_text()


def _sub(text, old, new):
    assert old in text
    return text.replace(old, new, 1)


def _refused(argv, capsys, message):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.count("\n") == 1 and err.startswith("diffgait: error: "), err
    assert re.search(message, err), err
    return err


BAD_FILES = [
    ("400-digit integer", _sub(FIN, "lengths_mm   = [70", "lengths_mm   = [" + "9" * 400),
     r"\[rays\] lengths_mm\[0\] is a 400-digit whole number"),
    ("501 polynomial terms", _sub(FIN, "envelope_mm = [20, 25, 30, 30, 25, 20]", "envelope_poly_mm = [20" + ", 0" * 500 + "]"),
     r"envelope_poly_mm has 501 coefficients; at most 8"),
    ("huge on_ray", FIN + "[chain]\non_ray = " + "9" * 30 + "\nlink_lengths_mm = [10]\n", r"on_ray is a 30-digit whole number"),
    ("micron widths", _sub(FISH, "widths_mm  = [40, 36, 30, 22, 12]", "widths_mm  = [1e-6, 1e-6, 1e-6, 1e-6, 1e-6]"),
     r"\[chain\] widths_mm\[0\] = 1e-06 mm is below 1 mm"),
    ("micron heights", _sub(FISH, "heights_mm = [40, 36, 30, 22, 12]", "heights_mm = [40, 36, 30, 22, 0.5]"),
     r"\[chain\] heights_mm\[4\] = 0.5 mm is below 1 mm"),
    ("micron link", _sub(FISH, "[60, 55, 50, 45]", "[60, 55, 50, 1e-3]"), r"link_lengths_mm\[3\] = 0.001 mm is below 1 mm"),
    ("micron ray", _sub(FIN, "[70, 80, 90", "[70, 1e-6, 90"), r"\[rays\] lengths_mm\[1\] = 1e-06 mm is below 1 mm"),
    ("rays too close", _sub(FIN, "[0, 50, 100", "[0, 50, 50.0001"), r"positions_mm\[2\] = 50.0001 mm is 0.0001 mm from"),
    ("kilometre ray", _sub(FIN, "[70, 80, 90", "[70, 1e9, 90"), r"lengths_mm\[1\] = 1e\+09 mm is beyond any swimming robot"),
    ("zero drag", FIN + "[hydro]\ndrag_coefficient = 0\n", r"\[hydro\] drag_coefficient = 0 must be > 0"),
    ("zero drag area", FIN + "[hydro]\ndrag_area_mm2 = 0\n", r"\[hydro\] drag_area_mm2 = 0 must be > 0"),
    ("zero normal coefficient", FIN + "[hydro]\nfin_normal_coefficient = 0\n", r"fin_normal_coefficient = 0 must be > 0"),
    ("nominal speed", FIN + "[hydro]\nnominal_speed_m_s = 1e6\n", r"nominal_speed_m_s = 1e\+06 is beyond any swimming robot"),
    ("aliased wave", _sub(FIN, "wavelength_mm = 250", "wavelength_mm = 1e-9"),
     r"\[wave\] wavelength_mm = 1e-09 is shorter than two ray spacings \(100 mm\)"),
    ("aliased range", FIN + "[ranges]\nwavelength_mm = [1e-9, 1e-8]\n", r"\[ranges\] wavelength_mm low end 1e-09 is shorter"),
    ("chain wave", _sub(FISH, "wavelength_mm = 330", "wavelength_mm = 100"),
     r"wavelength_mm = 100 is shorter than twice the longest link \(120 mm\)"),
    ("escape code", _sub(FIN, 'name = "myfin"', 'name = "my\\u001b[2Jfin"'),
     r"name = str 'my\\x1b\[2Jfin' holds the control character '\\x1b'"),
    ("newline in a ray name", _sub(FIN, "[rays]", '[rays]\nnames = ["a", "b\\nc", "d", "e", "f", "g"]'),
     r"\[rays\] names\[1\] = str 'b\\nc' holds the control character"),
]


@pytest.mark.parametrize("case,text,message", BAD_FILES, ids=[b[0] for b in BAD_FILES])
def test_hostile_robot_file_is_one_line(case, text, message, tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    _refused(["robot", "check", str(path)], capsys, message)
    with pytest.raises(ValueError, match=message):  # the library reads it the same way
        robots.load(path)


def test_robot_files_are_read_with_a_size_cap(tmp_path, capsys):
    _refused(["evaluate", "--robot", str(tmp_path)], capsys, r"is a folder; give a robot file")
    _refused(["evaluate", "--robot", ""], capsys, r"^diffgait: error: --robot needs a file name")
    _refused(["robot", "check", ""], capsys, r"robot check needs a robot")
    big = tmp_path / "big.toml"
    big.write_text(FIN + "#" * (robots.MAX_FILE_BYTES + 1))
    _refused(["gait", "--robot", str(big)], capsys, r"big.toml is larger than 1024 KiB")
    fifo = tmp_path / "pipe.toml"
    os.mkfifo(fifo)  # nobody writes to it: opening it to read would wait for ever

    def hung(*_):
        raise TimeoutError("reading a named pipe hung")

    old = signal.signal(signal.SIGALRM, hung)
    signal.alarm(20)
    try:
        _refused(["gait", "--robot", str(fifo)], capsys, r"pipe.toml is not a regular file")
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
    # last: without the cap this reads without end (a MemoryError after about 11 s)
    _refused(["evaluate", "--robot", "/dev/zero"], capsys, r"robot file /dev/zero is not a regular file")


def test_a_byte_order_mark_is_dropped(tmp_path):
    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbf" + FIN.encode())
    assert robots.load(path) == robots.loads(FIN)


# ----------------------------------------------------------------------------- names and the writer


@given(st.text(max_size=30))
def test_robot_show_escapes_every_name(name):
    """The writer escapes quotes, backslashes and control characters (TOML 1.0): any name reads back
    as itself; the loader then takes it, or refuses a control character in one line."""
    p = dataclasses.replace(dg.get_preset("knifefish8"), name=name or "x", description=name)
    text = robots.dump(p)
    doc = tomllib.loads(text)
    assert doc["name"] == (name or "x") and doc.get("description", "") == name
    if any(ord(c) < 0x20 or 0x7F <= ord(c) <= 0x9F for c in name):
        with pytest.raises(ValueError, match="holds the control character"):
            robots.loads(text)
    elif (name or "x").strip():
        q = robots.loads(text)
        assert q == p and q.name == (name or "x")


def test_robot_show_json(capsys):
    assert main(["robot", "show", "manta", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc == tomllib.loads(robots.dump(dg.get_preset("manta")))
    assert doc["chain"]["on_ray"] == 2 and doc["rays"]["positions_mm"] == [0.0, 100.0, 200.0]
    # the options may come before the robot, as in every other command
    assert main(["robot", "show", "--json", "manta"]) == 0
    assert json.loads(capsys.readouterr().out) == doc


# ----------------------------------------------------------------------------- the one wavelength check


def test_check_wavelength_for_rays_chains_and_the_manta():
    kf, c4, manta = (dg.get_preset(n) for n in ("knifefish8", "carangiform4", "manta"))
    assert robots.shortest_wavelength(kf) == (pytest.approx(0.08), "two ray spacings")
    links = c4.chain.link_lengths
    assert robots.shortest_wavelength(c4) == (pytest.approx(2 * max(links)), "twice the longest link")
    robots.check_wavelength(c4, 2 * max(links))
    with pytest.raises(ValueError, match=r"wavelength = 1e-09 mm is shorter than twice the longest link"):
        robots.check_wavelength(c4, 1e-12)
    with pytest.raises(ValueError, match=r"X = 60 is shorter than two ray spacings \(80 mm\)"):
        robots.check_wavelength(kf, np.asarray([0.3, 0.06, 0.2]), "X =", unit="")
    with pytest.raises(ValueError, match=r"must be a finite number > 0"):
        robots.check_wavelength(kf, np.asarray([0.3, np.nan]))
    assert robots.shortest_wavelength(manta)[1] == "two ray spacings"  # the gait's wave is the rays'
    # every chain's derived optimiser bounds stay above what it can follow
    for name in dg.preset_names():
        p = dg.get_preset(name)
        assert p.wavelength_bounds[0] >= robots.shortest_wavelength(p)[0]


def test_every_entry_refuses_an_aliased_wave(capsys):
    _refused(["evaluate", "--preset", "carangiform4", "--wavelength", "1e-9"], capsys,
             r"--wavelength 1e-09 is shorter than twice the longest link \(110 mm\)")
    _refused(["gait", "--preset", "paper-serial", "--wavelength", "100"], capsys, r"--wavelength 100 is shorter")
    with pytest.raises(ValueError, match=r"wavelength_mm = 1e-09 is shorter than two ray spacings"):
        sweep.make_space("knifefish8", ["wavelength_mm=1e-9:1e-8:4"])
    with pytest.raises(ValueError, match=r"wavelength_mm = 50 is shorter than twice the longest link"):
        sweep.make_space("carangiform4", ["wavelength_mm=50:200:4"])
    seg = schedule.Segment(1.0, (("wavelength_mm", 1e-9),), "segment 1")
    with pytest.raises(ValueError, match=r"^wavelength_mm = 1e-09 is shorter than two ray spacings"):
        schedule.segment_params(dg.get_preset("knifefish8"), seg)


def test_gait_values_are_checked_once_at_the_edge():
    kf = dg.get_preset("knifefish8")
    for kw, match in ((dict(frequency=0.0), r"^frequency = 0 Hz must be a finite number > 0"),
                      (dict(harmonics=0, m=1.0), r"^harmonics = 0 must be a whole number from 1 to 64"),
                      (dict(harmonics=float("inf"), m=1.0), r"^harmonics = inf must be a whole number"),
                      (dict(m=3.0, harmonics=3), r"shape parameter m = 3"),
                      (dict(nodal_point=0.5), r"^nodal point 500 mm is off the fin"),
                      (dict(wavelength=0.01), r"^wavelength = 10 mm is shorter than two ray spacings")):
        with pytest.raises(ValueError, match=match):
            kf.gait_params(**kw)
    with pytest.raises(ValueError, match=r"^nodal point 400 mm is off the body \(0 to 290 mm\)"):
        dg.get_preset("paper-serial").gait_params(nodal_point=0.4)
    from diffgait import gaits
    from diffgait.cli import _common

    assert _common.MAX_HARMONICS == gaits.MAX_HARMONICS  # the CLI's copy (its parser imports no JAX)


# ----------------------------------------------------------------------------- messages


def test_robot_check_prints_no_300_digit_number(tmp_path, capsys):
    path = tmp_path / "fast.toml"
    path.write_text(_sub(FIN, "speed_deg_s = 300", "speed_deg_s = 1e300"))
    assert main(["robot", "check", str(path)]) == 0
    out = capsys.readouterr().out
    assert "1e+300" in out and max(len(w) for w in re.findall(r"[0-9][0-9.e+-]*", out)) < 20


def test_schedule_messages_name_the_segment_once_and_the_type_in_words(tmp_path):
    seg = schedule.Segment(1.0, (("harmonics", 0),), "segment 1")
    with pytest.raises(ValueError, match=r"^harmonics = 0 must be from 1"):
        schedule.segment_params(dg.get_preset("knifefish8"), seg)
    doc = {"robot": "knifefish8", "rate_hz": float("nan"), "segment": [{"duration_s": 1.0}]}
    with pytest.raises(ValueError, match=r"rate_hz = nan must be a finite number"):
        schedule.plan_from_dict(doc)
    doc = {"robot": "knifefish8", "segment": [{"duration_s": 1.0, "harmonics": 1.5}]}
    with pytest.raises(ValueError, match=r"harmonics = 1.5 must be a whole number$"):
        schedule.plan_from_dict(doc)


def test_a_serial_robot_without_a_free_body_says_why(capsys):
    from diffgait.cli import evaluate

    note = evaluate._why_not_multibody(dg.get_preset("paper-serial"))
    assert "needs head_length_mm > 0, widths_mm, heights_mm" in note and "--model multibody" in note
    assert evaluate._why_not_multibody(dg.get_preset("knifefish8")) is None
    body = robots.loads(_sub(FISH, "head_length_mm = 120", "head_length_mm = 0").replace(
        "[40, 36, 30, 22, 12]", "[36, 30, 22, 12]").replace("[8, 14, 21, 28, 33]", "[0, 14, 21, 28, 33]"))
    assert "needs head_length_mm > 0 in" in evaluate._why_not_multibody(body)
    assert main(["evaluate", "--preset", "paper-serial", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["model"] == "reactive" and doc["note"] == note
