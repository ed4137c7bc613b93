"""The ``diffgait gait`` command: tables in degrees, JSON keys, one-line errors with exit 2."""

import csv
import dataclasses
import io
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import diffgait as dg
from diffgait.cli import main

ROOT = Path(__file__).resolve().parents[1]


def test_csv_table_is_the_library_gait_in_degrees(capsys):
    assert main(["gait", "--preset", "knifefish8", "--rate", "40", "--cycles", "2"]) == 0
    rows = list(csv.reader(io.StringIO(capsys.readouterr().out)))
    assert rows[0] == ["time_s"] + [f"ray{i}_deg" for i in range(1, 9)]
    table = np.array(rows[1:], float)
    assert table.shape == (80, 9)
    p = dg.get_preset("knifefish8")
    ref = np.degrees(np.asarray(dg.ray_angles(table[:, 0], p.rays(), p.gait_params())))
    np.testing.assert_allclose(table[:, 1:], ref, atol=1e-6)


def test_json_output_has_every_key_and_value(tmp_path):
    out = tmp_path / "g.json"
    code = main(["gait", "--preset", "knifefish8", "--m", "1.5", "--harmonics", "4", "--frequency", "2",
                 "--wavelength", "350", "--backward", "--angle", "exact", "--rate", "20", "--out", str(out)])
    assert code == 0
    doc = json.loads(out.read_text())
    assert set(doc) >= {"time_s", "joints", "angles_deg", "params", "positions_mm", "lengths_mm"}
    assert len(doc["time_s"]) == 10 and len(doc["angles_deg"]) == 10 and len(doc["angles_deg"][0]) == 8
    params = doc["params"]
    assert params["m"] == 1.5 and params["harmonics"] == 4 and params["frequency_hz"] == 2.0
    assert params["wavelength_mm"] == pytest.approx(350.0) and params["direction"] == "backward"
    assert params["angle_form"] == "exact" and params["envelope"]["form"] == "polynomial"
    assert doc["positions_mm"][1] == pytest.approx(40.0) and doc["lengths_mm"][0] == pytest.approx(80.0)
    p = dg.get_preset("knifefish8")
    gp = p.gait_params(m=1.5, harmonics=4, frequency=2.0, wavelength=0.35, backward=True)
    ref = np.degrees(np.asarray(dg.ray_angles(np.asarray(doc["time_s"]), p.rays(), gp, "exact")))
    np.testing.assert_allclose(doc["angles_deg"], ref, atol=1e-5)


def test_m_alone_defaults_to_three_harmonics_and_harmonics_alone_to_m_one(capsys):
    main(["gait", "--preset", "knifefish8", "--m", "0.8", "--format", "json"])
    assert json.loads(capsys.readouterr().out)["params"]["harmonics"] == 3
    main(["gait", "--preset", "knifefish8", "--harmonics", "2", "--format", "json"])
    assert json.loads(capsys.readouterr().out)["params"]["m"] == 1.0


@pytest.mark.parametrize(
    "args,message",
    [
        (["--preset", "tuna"], "unknown preset 'tuna'"),
        (["--preset", "knifefish8", "--m", "2.5"], "shape parameter m = 2.5"),
        (["--preset", "knifefish8", "--m", "nan"], "shape parameter m = nan"),
        (["--preset", "knifefish8", "--harmonics", "0"], "--harmonics 0 must be a whole number from 1 to 64"),
        (["--preset", "knifefish8", "--wavelength", "0"], "--wavelength 0 must be"),
        (["--preset", "knifefish8", "--frequency", "-1"], "--frequency -1 must be"),
        (["--preset", "knifefish8", "--rate", "0"], "rate = 0"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(args, message, capsys):
    assert main(["gait"] + args) == 2
    err = capsys.readouterr().err
    assert err.startswith("diffgait: error: ") and message in err and err.count("\n") == 1


def test_ray_beyond_reach_is_named(capsys, monkeypatch):
    p = dg.get_preset("knifefish8")
    big = dg.PolynomialEnvelope(np.asarray([0.09]))
    monkeypatch.setitem(dg.PRESETS, "knifefish8", dataclasses.replace(p, envelope=big))
    assert main(["gait", "--preset", "knifefish8"]) == 2
    assert "ray 1 (x = 0 mm) is 80 mm long" in capsys.readouterr().err


def test_subprocess_exit_code_and_no_traceback():
    r = subprocess.run([sys.executable, "-m", "diffgait", "gait", "--preset", "knifefish8", "--m", "7"],
                       cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.strip().startswith("diffgait: error: shape parameter m = 7")


def test_version_is_the_package_version(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0 and capsys.readouterr().out.strip() == f"diffgait {dg.__version__}"


def test_ctrl_c_while_the_command_loads_is_one_line_and_exit_130():
    """SIGINT in the middle of the imports (here: right after the CLI package loaded, before the
    command's modules and JAX are in use): one line, no traceback, status 130."""
    code = "import os, signal; import diffgait.cli; os.kill(os.getpid(), signal.SIGINT); import time; time.sleep(5)"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 130, r.stderr
    assert r.stderr == "diffgait: interrupted while starting; nothing was run or written\n"


def test_a_swallowed_ctrl_c_still_ends_the_command_as_interrupted(monkeypatch, capsys):
    """A library callback may catch the KeyboardInterrupt (XLA's gc callback does): the command
    must not then exit 0 as if it had finished."""
    from diffgait import _interrupt
    from diffgait.cli import gait

    def run_and_swallow(args):
        try:
            _interrupt._handler(2, None)
        except KeyboardInterrupt:
            pass  # what the callback does
        return 0

    monkeypatch.setattr(gait, "run", run_and_swallow)
    assert main(["gait", "--preset", "knifefish8"]) == 130
    assert capsys.readouterr().err.startswith("diffgait: interrupted; ")
