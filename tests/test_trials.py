"""Trials files (diffgait.trials) and the [calibration] table of a robot file: reading, bad input, refusals.

Everything here is refused or read before any model runs, so these tests compile nothing.
"""

import re

import pytest

from diffgait import robots, trials
from diffgait.cli import main

HEAD = "trial,frequency_hz,wavelength_mm,envelope_scale,backward,speed_m_s,speed_m_s_sd,thrust_n,power_w,power_kind\n"
GOOD = HEAD + "a,1.0,280,1,false,0.12,0.01,0.02,0.005,mechanical\nb,1.5,300,0.8,,0.15,,,0.009,electrical\n"


def test_a_trials_file_reads_in_si_units():
    data = trials.parse(GOOD, "t.csv")
    a, b = data.trials
    assert (a.label, a.row, a.frequency, a.wavelength, a.envelope_scale) == ("a", 2, 1.0, 0.28, 1.0)
    assert a.value("speed") == 0.12 and a.sd_of("speed") == 0.01 and a.value("thrust") == 0.02
    assert b.value("thrust") is None and b.sd_of("speed") is None and b.power_kind == "electrical"
    assert data.quantities == ("speed", "thrust", "power") and len(data.sha256) == 64


def test_the_template_reads_back_once_filled_in():
    text = trials.template(robots.get_preset("knifefish8"), ("speed", "thrust", "power"))
    lines = text.splitlines()
    header = next(line for line in lines if not line.startswith("#")).split(",")
    rows = [line.split(",") for line in lines if not line.startswith("#")][1:]
    assert len(rows) == 3 and "speed_m_s" in header and "heading_rate_rad_s" not in header
    with pytest.raises(ValueError, match="no measured value"):  # as printed: to fill in
        trials.parse(text, "template.csv")
    k = header.index("speed_m_s")
    filled = [",".join(r[:k] + [f"0.{i + 1}"] + r[k + 1:]) for i, r in enumerate(rows)]
    data = trials.parse("\n".join(lines[:-3] + filled) + "\n", "filled.csv")
    assert [t.value("speed") for t in data.trials] == [0.1, 0.2, 0.3]
    assert data.trials[1].frequency == robots.get_preset("knifefish8").frequency


def test_multibody_template_has_the_heading_rate(capsys):
    assert main(["calibrate", "--template", "--preset", "carangiform4"]) == 0
    out = capsys.readouterr().out
    assert "heading_rate_rad_s" in out.splitlines()[4] and len(out.splitlines()) == 8


BAD = [
    ("missing column", "speed_m_s\n0.1\n0.2\n", r"line 1: the header has no frequency_hz column"),
    ("unknown column", "frequency_hz,wavelength_mm,speed_m_s,colour\n1,280,0.1,red\n", r"column 'colour' is not a known"),
    ("unit in the name", "frequency_hz,wavelength_m,speed_m_s\n1,0.28,0.1\n",
     r"column 'wavelength_m' is not a known column; write it as wavelength_mm"),
    ("speed in mm/s", "frequency_hz,wavelength_mm,speed_mm_s\n1,280,100\n", r"'speed_mm_s' .*write it as speed_m_s"),
    ("unit in a cell", "frequency_hz,wavelength_mm,speed_m_s\n1,280 mm,0.1\n1,300,0.1\n",
     r"row 1 \(line 2\), column wavelength_mm: '280 mm' is not a number \(the unit belongs in the column's name"),
    ("NaN", "frequency_hz,wavelength_mm,speed_m_s\n1,280,0.1\n1,300,nan\n",
     r"row 2 \(line 3\), column speed_m_s: nan is not a finite number"),
    ("negative forward speed", "frequency_hz,wavelength_mm,speed_m_s\n1,280,0.1\n1,300,-0.05\n",
     r"row 2 \(line 3\), column speed_m_s: -0.05 m/s for a forward gait"),
    ("positive backward speed", "frequency_hz,wavelength_mm,backward,speed_m_s\n1,280,true,0.1\n1,300,true,-0.1\n",
     r"row 1 \(line 2\), column speed_m_s: 0.1 m/s for a backward gait"),
    ("duplicate", "frequency_hz,wavelength_mm,speed_m_s\n1,280,0.1\n1.2,280,0.2\n1,280,0.1\n",
     r"row 3 \(line 4\): the same as row 1 in every column"),
    ("one row", "frequency_hz,wavelength_mm,speed_m_s\n1,280,0.1\n", r"1 trial row\(s\); a calibration needs at least 2"),
    ("no measured column", "frequency_hz,wavelength_mm\n1,280\n2,280\n", r"no measured column"),
    ("sd alone", "frequency_hz,wavelength_mm,speed_m_s,thrust_n_sd\n1,280,0.1,0.01\n2,280,0.2,0.01\n",
     r"column thrust_n_sd has no thrust_n column"),
    ("zero sd", "frequency_hz,wavelength_mm,speed_m_s,speed_m_s_sd\n1,280,0.1,0\n2,280,0.2,0.01\n",
     r"row 1 \(line 2\), column speed_m_s_sd: 0 must be > 0"),
    ("power of no kind", "frequency_hz,wavelength_mm,power_w\n1,280,0.1\n2,280,0.2\n", r"power_w needs a power_kind"),
    ("bad power kind", "frequency_hz,wavelength_mm,power_w,power_kind\n1,280,0.1,thermal\n2,280,0.2,mechanical\n",
     r"row 1 \(line 2\), column power_kind: 'thermal' must be mechanical or electrical"),
    ("short row", "frequency_hz,wavelength_mm,speed_m_s\n1,280\n2,280,0.2\n", r"row 1 \(line 2\): 2 cell\(s\)"),
    ("backward word", "frequency_hz,wavelength_mm,backward,speed_m_s\n1,280,maybe,0.1\n2,280,no,0.2\n",
     r"column backward: 'maybe' must be true or false"),
    ("envelope scale", "frequency_hz,wavelength_mm,envelope_scale,speed_m_s\n1,280,0,0.1\n2,280,1,0.2\n",
     r"column envelope_scale: 0 must be > 0"),
    ("absurd speed", "frequency_hz,wavelength_mm,speed_m_s\n1,280,120\n2,280,0.2\n",
     r"120 m/s is beyond any swimming robot \(is the unit m/s\?\)"),
    ("column twice", "frequency_hz,wavelength_mm,speed_m_s,speed_m_s\n1,280,0.1,0.1\n", r"column speed_m_s is given twice"),
]


@pytest.mark.parametrize("text,pattern", [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_bad_trials_are_refused_naming_the_row_and_column(text, pattern):
    with pytest.raises(ValueError, match=pattern):
        trials.parse(text, "trials.csv")


def test_the_command_refuses_bad_trials_in_one_line_and_writes_nothing(tmp_path, capsys):
    csv = tmp_path / "trials.csv"
    csv.write_text("frequency_hz,wavelength_mm,speed_m_s\n1,280,0.1\n1,300,-0.05\n")
    out = tmp_path / "cal.toml"
    assert main(["calibrate", "--preset", "knifefish8", "--trials", str(csv), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("diffgait: error: ") and err.count("\n") == 1 and "column speed_m_s" in err
    assert not out.exists() and list(tmp_path.iterdir()) == [csv]


@pytest.mark.parametrize("args,pattern", [
    (["--trials", "t.csv"], r"give --out FILE.toml"),
    (["--out", "x.toml"], r"give --trials FILE.csv"),
    (["--template", "--trials", "t.csv"], r"--template .* takes no --trials"),
    (["--trials", "t.csv", "--out", "x.txt"], r"a robot file ends in .toml"),
    (["--trials", "t.csv", "--out", "t.csv"], r"is an input of this command"),
    (["--trials", "t.csv", "--out", "x.toml", "--figure", "f.bmp"], r"--figure f.bmp: the file ends in .bmp"),
    (["--trials", "t.csv", "--out", "x.toml", "--params", "added_mass"], r"'added_mass' is not a coefficient of the fin"),
    (["--trials", "missing.csv", "--out", "x.toml"], r"--trials missing.csv: no such file"),
])
def test_the_command_refuses_bad_options(args, pattern, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "t.csv").write_text(GOOD)
    assert main(["calibrate", "--preset", "knifefish8"] + args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and re.search(pattern, err), err


def test_a_gait_the_servos_cannot_play_is_refused_naming_the_row(tmp_path, capsys):
    csv = tmp_path / "t.csv"
    csv.write_text("trial,frequency_hz,wavelength_mm,speed_m_s\nok,1,280,0.1\nfast,5,280,0.3\n")
    assert main(["calibrate", "--preset", "knifefish8", "--trials", str(csv), "--out", str(tmp_path / "o.toml"),
                 "--params", "drag_area_mm2"]) == 2
    err = capsys.readouterr().err
    assert "line 3 (fast)" in err and "servos" in err and err.count("\n") == 1


def test_a_serial_robot_on_the_reactive_model_is_refused(capsys):
    assert main(["calibrate", "--template", "--preset", "paper-serial"]) == 2
    assert "reactive model" in capsys.readouterr().err


# ---- the [calibration] table


def _calibrated_text(**change):
    base = robots.dump(robots.get_preset("knifefish8"))
    table = {"model": '"fin"', "fin_hull": '"keel"', "parameters": '["fin_normal_coefficient"]', "values": "[1.5]",
             "log_covariance": "[0.0004]", "trials": "6", "dof": "5", "residual_sd_log_speed": "0.05",
             "source": '"t.csv"', "source_sha256": '"' + "a" * 64 + '"'}
    table.update(change)
    return base + "\n[calibration]\n" + "".join(f"{k} = {v}\n" for k, v in table.items() if v is not None)


def test_a_fin_calibration_from_before_the_keel_is_refused_saying_what_changed_and_how_to_recalibrate():
    for fin_hull in (None, '"spheroid"'):
        with pytest.raises(ValueError, match=r"before it had a keel.*calibrate again .*or delete \[calibration\]") as e:
            robots.loads(_calibrated_text(fin_hull=fin_hull), "old.toml")
        assert "\n" not in str(e.value) and str(e.value).startswith("old.toml: [calibration]")


def test_a_calibration_table_round_trips():
    text = _calibrated_text()
    robot = robots.loads(text, "r.toml")
    cal = robot.calibration
    assert cal.parameters == ("fin_normal_coefficient",) and cal.values == (1.5,) and cal.dof == 5
    assert dict(cal.residual_sd) == {"speed": 0.05}
    again = robots.dump(robot)
    assert robots.loads(again, "again") == robot and "[calibration]" in again
    assert robot != robots.get_preset("knifefish8")  # the record is part of the robot's identity


@pytest.mark.parametrize("change,pattern", [
    ({"values": "[1.7]"}, r"\[calibration\] values\[0\] = 1.7 does not match \[hydro\] fin_normal_coefficient = 1.5"),
    ({"parameters": '["multibody_added_mass"]'}, r"'multibody_added_mass' is not a coefficient of the fin model"),
    ({"log_covariance": "[-1.0]"}, r"log_covariance is not a covariance"),
    ({"log_covariance": "[1.0, 2.0]"}, r"log_covariance must be 1 finite numbers"),
    ({"dof": None}, r"\[calibration\] has no dof"),
    ({"colour": '"red"'}, r"\[calibration\] colour is not a known key"),
    ({"source_sha256": '"xyz"'}, r"source_sha256 must be 64 hexadecimal digits"),
    ({"model": '"cfd"'}, r"model = 'cfd' is not one of fin, multibody"),
])
def test_a_bad_calibration_table_is_refused(change, pattern):
    with pytest.raises(ValueError, match=pattern):
        robots.loads(_calibrated_text(**change), "r.toml")


def test_evaluate_refuses_a_calibration_that_does_not_match_in_one_line(tmp_path, capsys):
    robot = tmp_path / "r.toml"
    robot.write_text(_calibrated_text(values="[1.7]"))
    assert main(["evaluate", "--robot", str(robot)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "does not match [hydro] fin_normal_coefficient" in err


def test_multibody_coefficients_belong_to_a_serial_body():
    text = robots.dump(robots.get_preset("knifefish8")).replace("[hydro]", "[hydro]\nmultibody_added_mass = 1.2", 1)
    with pytest.raises(ValueError, match=r"multibody_added_mass is a coefficient of a serial body"):
        robots.loads(text, "r.toml")
    serial = robots.get_preset("carangiform4")
    assert "multibody_added_mass = 1.0" in robots.dump(serial)
