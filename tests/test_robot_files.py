"""Robot files: the built-in presets round-trip through ``robot show``, users' own robots run
through every command, every bad file is one line with exit 2, and the repository is self-contained."""

import csv
import io
import json
import re
from pathlib import Path

import numpy as np
import pytest

import diffgait as dg
from diffgait import robots
from diffgait.cli import main

ROOT = Path(__file__).resolve().parents[1]
ROBOTS = Path(__file__).resolve().parent / "fixtures" / "robots"
MYFIN, FISH4 = ROBOTS / "myfin.toml", ROBOTS / "fish4.toml"


def test_no_file_refers_outside_the_repository():
    """Nothing a user's clone holds may point at a folder beside the repository."""
    needles = [".." + "/shared", "shared" + "/data", "REFERENCES" + ".md", "NOTES" + ".md"]  # (not this file's own text)
    bad = []
    for folder in ("diffgait", "tests", "experiments"):
        for path in (ROOT / folder).rglob("*"):
            if path.suffix in (".py", ".toml", ".md", ".csv", ".txt", ".json") and path.is_file():
                text = path.read_text(errors="replace")
                if any(n in text for n in needles):
                    bad.append(str(path.relative_to(ROOT)))
    for name in ("README.md", "pyproject.toml", ".ci/run"):
        if any(n in (ROOT / name).read_text() for n in needles):
            bad.append(name)
    assert bad == []


def test_bundled_datasets_load_by_name_from_anywhere(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert dg.datasets.names() == ("lamprey", "prickleback", "zebrafish")
    for name in dg.datasets.names():
        assert dg.datasets.path(name).is_file()
    rec = dg.datasets.load("prickleback")  # the frame rate the file lacks comes with the dataset
    assert rec.fps == 60.0 and rec.xy.shape[1] == 8
    assert dg.load_recording("zebrafish").fps == 50.0
    licence = (dg.datasets.path("lamprey").parent / "README.md").read_text()
    assert "CC BY 4.0" in licence and "fishmechr" in licence
    widths = dg.datasets.body_widths()
    assert widths["s"][0] == 0 and widths["s"][-1] == pytest.approx(1.0) and np.all(widths["eel"] >= 0)
    with pytest.raises(ValueError, match="unknown dataset 'tuna'; bundled datasets: lamprey, prickleback, zebrafish"):
        dg.datasets.path("tuna")


@pytest.mark.slow
def test_fit_takes_a_bundled_name(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["fit", "lamprey", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["frequency_hz"] == pytest.approx(3.85, abs=0.05) and "fishmechr" in rep["attribution"]


# ----------------------------------------------------------------------------- round trips


def _table(args, capsys):
    assert main(["gait"] + args + ["--rate", "40"]) == 0
    return capsys.readouterr().out


@pytest.mark.parametrize("name", ["knifefish8", "manta", "paper-serial"])
def test_every_preset_round_trips_through_robot_show(name, tmp_path, capsys):
    assert main(["robot", "show", name]) == 0
    text = capsys.readouterr().out
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    loaded = robots.load(path)
    assert loaded == dg.get_preset(name) and robots.dump(loaded) == text  # a fixed point
    for gait in ([], ["--m", "1.6", "--harmonics", "4", "--backward"]):
        assert _table(["--preset", name] + gait, capsys) == _table(["--robot", str(path)] + gait, capsys)


def test_the_preset_files_are_the_presets():
    """One source of truth: the package's TOML files are what ``get_preset`` returns."""
    for name in dg.preset_names():
        assert robots.load(robots.preset_path(name)) == dg.get_preset(name)
    k = dg.get_preset("knifefish8")
    assert k.ray_positions == tuple(i * 0.04 for i in range(8)) or np.allclose(k.ray_positions, np.arange(8) * 0.04)
    assert k.speed_limit == pytest.approx(np.radians(60) / 0.2)


def test_dump_writes_numbers_that_read_back_exactly():
    """The writer picks, per number, a decimal that converts back to the identical float."""
    p = robots.loads(MYFIN.read_text())
    odd = dict(ray_lengths=tuple(v + 1e-7 / 3 for v in p.ray_lengths), frequency=1 / 3.0, wavelength=0.4 / 3)
    import dataclasses

    q = dataclasses.replace(p, **odd)
    r = robots.loads(robots.dump(q))
    assert r.ray_lengths == q.ray_lengths and r.frequency == q.frequency and r.wavelength == q.wavelength


# ----------------------------------------------------------------------------- users' own robots


def test_chain_robot_geometry_and_derived_defaults():
    p = robots.load(FISH4)
    assert p.kind == "serial" and p.file_kind == "chain"
    ch = p.chain
    assert ch.head_length == pytest.approx(0.120) and ch.joint_positions[-1] == pytest.approx(0.330)
    assert ch.widths[0] == pytest.approx(0.040) and len(ch.heights) == 5 and ch.active_length == pytest.approx(0.330)
    assert p.torque_limit == 0.25 and p.mass == 0.45
    assert p.tail_span == pytest.approx(0.012) and p.drag_area == pytest.approx(np.pi / 4 * 0.04 * 0.04)
    assert float(p.envelope(0.330)) == pytest.approx(0.033) and float(p.envelope(0.120)) == pytest.approx(0.008)
    # the first link starts behind the head: the chain's base is at x = 120 mm on the wave
    pts = np.asarray(dg.chain_joints(np.asarray([0.0]), dg.Chain.from_spec(ch), p.gait_params()))[0]
    assert pts[0, 0] == pytest.approx(0.120) and np.allclose(np.hypot(*np.diff(pts, axis=0).T), ch.link_lengths)


@pytest.mark.slow
@pytest.mark.parametrize("robot", [MYFIN, FISH4], ids=["six-ray fin", "four-link fish"])
def test_users_robot_runs_through_every_command(robot, tmp_path, capsys):
    r = ["--robot", str(robot)]
    assert main(["robot", "check", str(robot)]) == 0
    assert "within every limit" in capsys.readouterr().out
    assert main(["gait"] + r + ["--m", "1.3", "--out", str(tmp_path / "g.json")]) == 0
    doc = json.loads((tmp_path / "g.json").read_text())
    assert doc["params"]["robot_file"] == str(robot) and len(doc["joints"]) == (6 if robot == MYFIN else 4)
    assert main(["evaluate"] + r + ["--self-propelled", "--json"]) == 0
    ev = json.loads(capsys.readouterr().out)
    assert ev["self_propelled_speed_m_s"] > 0
    assert main(["optimize"] + r + ["--steps", "20", "--starts", "2", "--json", "--quiet"]) == 0
    opt = json.loads(capsys.readouterr().out)
    assert opt["preset"] == robot.stem and opt["constraints"]["satisfied"]
    assert opt["optimised"]["objective"] >= opt["baseline"]["objective"]
    if robot == FISH4:  # a serial body swims free (multibody) and its servos' stall torque is a constraint
        assert opt["model"] == "multibody" and min(opt["constraints"]["torque_n_m"]["margin"]) >= 0
    assert main(["export"] + r + ["--out", str(tmp_path / "servo.csv")]) == 0
    rows = list(csv.reader(io.StringIO((tmp_path / "servo.csv").read_text())))
    assert len(rows[0]) == 1 + len(doc["joints"]) and len(rows) == 51


@pytest.mark.slow
def test_optimize_config_names_a_robot_file_relative_to_itself(tmp_path, capsys):
    (tmp_path / "fin.toml").write_text(MYFIN.read_text())
    (tmp_path / "job.toml").write_text('robot = "fin.toml"\nsteps = 0\nstarts = 1\n')
    assert main(["optimize", "--config", str(tmp_path / "job.toml"), "--json", "--quiet"]) == 0
    assert json.loads(capsys.readouterr().out)["preset"] == "myfin"


# ----------------------------------------------------------------------------- bad files

BASE = MYFIN.read_text()
CHAIN = FISH4.read_text()


def _sub(text, old, new):
    assert old in text
    return text.replace(old, new, 1)


BAD = [
    ("unknown key", _sub(BASE, "[wave]", "[wave]\ncolour = 3"), r"\[wave\] colour is not a known key; known keys in \[wave\]"),
    ("wrong unit", _sub(BASE, "wavelength_mm = 250", "wavelength_m = 0.25"),
     r"\[wave\] wavelength_m is not a known key; write it as wavelength_mm"),
    ("missing key", _sub(BASE, "frequency_hz = 1.0", ""), r"\[wave\] frequency_hz is missing \(a number is required\)"),
    ("missing name", _sub(BASE, 'name = "myfin"', ""), r"name is missing"),
    ("wrong type", _sub(BASE, "frequency_hz = 1.0", 'frequency_hz = "fast"'),
     r"\[wave\] frequency_hz must be a number, got str 'fast'"),
    ("wrong kind", _sub(BASE, 'kind = "rays"', 'kind = "fins"'), r"kind = 'fins' is not one of 'rays', 'chain'"),
    ("out of order", _sub(BASE, "[0, 50, 100", "[0, 100, 50"),
     r"\[rays\] positions_mm\[2\] = 50 mm is not beyond positions_mm\[1\] = 100 mm; rays must be in order"),
    ("overlapping", _sub(BASE, "[0, 50, 100", "[0, 50, 50"), r"positions_mm\[2\] = 50 mm is not beyond"),
    ("zero length", _sub(BASE, "[70, 80, 90", "[70, 0, 90"), r"\[rays\] lengths_mm\[1\] = 0 must be > 0"),
    ("negative length", _sub(BASE, "[70, 80, 90", "[70, -80, 90"), r"\[rays\] lengths_mm\[1\] = -80 must be > 0"),
    ("lengths count", _sub(BASE, "[70, 80, 90, 90, 80, 70]", "[70, 80]"), r"lengths_mm has 2 value\(s\) for 6 ray"),
    ("unreachable envelope", _sub(BASE, "[20, 25, 30", "[20, 95, 30"),
     r"the envelope reaches 95 mm at ray2 \(x = 50 mm\), which is 80 mm long"),
    ("envelope count", _sub(BASE, "[20, 25, 30, 30, 25, 20]", "[20, 25]"),
     r"envelope_mm has 2 value\(s\); one value at each of the 6 rays needs 6"),
    ("zero wavelength", _sub(BASE, "wavelength_mm = 250", "wavelength_mm = 0"), r"\[wave\] wavelength_mm = 0 must be > 0"),
    ("not finite", _sub(BASE, "frequency_hz = 1.0", "frequency_hz = nan"), r"frequency_hz = float nan must hold finite"),
    ("toml syntax", _sub(BASE, "[wave]", "[wave"), r"not valid TOML: .*line \d+"),
    ("widths mismatch", _sub(CHAIN, "widths_mm  = [40, 36, 30, 22, 12]", "widths_mm  = [40, 36, 30]"),
     r"\[chain\] widths_mm has 3 value\(s\); the head and each of the 4 links need 5"),
    ("chain with rays", _sub(CHAIN, "[wave]", "[rays]\npositions_mm = [0]\nlengths_mm = [1]\n[wave]"),
     r'kind = "chain" takes no \[rays\] table'),
    ("negative link", _sub(CHAIN, "[60, 55", "[60, -55"), r"\[chain\] link_lengths_mm\[1\] = -55 must be > 0"),
    ("mass twice", _sub(CHAIN, "[chain]", "[chain]\nmass_kg = 1"), r"mass_kg is given twice"),
]


@pytest.mark.parametrize("case,text,message", BAD, ids=[b[0] for b in BAD])
def test_bad_robot_file_is_one_line_and_exit_2(case, text, message, tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    assert main(["robot", "check", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("diffgait: error: robot file ") and str(path) in err
    assert re.search(message, err), err
    assert main(["gait", "--robot", str(path)]) == 2  # every command reads it the same way


def test_unreadable_robot_files(tmp_path, capsys):
    assert main(["gait", "--robot", str(tmp_path / "none.toml")]) == 2
    assert "No such file or directory" in capsys.readouterr().err
    (tmp_path / "bin.toml").write_bytes(b"\xff\xfe\x00garbage")
    assert main(["gait", "--robot", str(tmp_path / "bin.toml")]) == 2
    assert "not a text file" in capsys.readouterr().err
    assert main(["gait", "--preset", "tuna"]) == 2
    assert "unknown preset 'tuna'; known presets: knifefish8, manta, paper-serial" in capsys.readouterr().err


def test_robot_check_reports_a_limit_exceeded(tmp_path, capsys):
    path = tmp_path / "fast.toml"
    path.write_text(_sub(BASE, "frequency_hz = 1.0", "frequency_hz = 4.0"))
    assert main(["robot", "check", str(path), "--json"]) == 1
    doc = json.loads(capsys.readouterr().out)
    assert not doc["within_limits"] and min(j["speed_margin_deg_s"] for j in doc["joints"]) < 0
    assert doc["waves_on_fin"] == pytest.approx(1.0) and len(doc["ray_amplitudes_deg"]) == 6
