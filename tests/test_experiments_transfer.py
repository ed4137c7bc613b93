"""experiments/transfer.py runs end to end under --quick, writes what it says, and resumes from
its kept stages (the numbers check the plumbing, not the models: its module doc)."""

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from diffgait import robots

ROOT = Path(__file__).resolve().parents[1]


def _run(out):
    r = subprocess.run([sys.executable, str(ROOT / "experiments" / "transfer.py"), "--quick", "--out", str(out)],
                       cwd=ROOT, env=dict(os.environ), capture_output=True, text=True, timeout=1500)
    assert r.returncode == 0, r.stderr[-2000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_transfer_quick_writes_its_json_figures_and_calibrated_robot(tmp_path):
    line = _run(tmp_path)
    doc = json.loads((tmp_path / "transfer.json").read_text())
    e = doc["robots"]["carangiform4"]["engines"]["complete"]
    held = e["held_out"]
    assert held["count"] == 8 and held["settled"] >= 3
    before, after = held["uncalibrated"], held["calibrated"]
    # MuJoCo swims the robot several times slower than the file's coefficients say; calibration closes it
    assert after["median_abs_error"] < 0.5 * before["median_abs_error"]
    assert -1 <= after["spearman"] <= 1
    assert set(e["optima"]) == {"nominal", "calibrated", "robust"}
    for label, o in e["optima"].items():
        assert o["constraints_satisfied"], label
        assert o["mujoco"]["speed"] > 0 and math.isfinite(o["regret"]), label
        assert o["regret"] == pytest.approx(1 - o["mujoco"]["speed"] / e["sweep_best_speed"])
    assert "robust_optimum" in e["optima"]["robust"]["robust"]
    cov = doc["robots"]["carangiform4"]["coverage"]
    assert cov["laplace"]["fits"] + len(cov["laplace"]["refused"]) == cov["seeds"] == 3
    assert cov["as_reported"]["seeds"] == 0  # a bootstrapped fit takes a minute: full runs only
    for version in ("laplace", "as_reported"):
        assert all(v is None or 0 <= v <= 1 for v in cov[version]["coverage"].values()), version
    cal = robots.load(tmp_path / "carangiform4_complete_calibrated.toml")
    assert cal.calibration is not None and cal.calibration.trials == e["trials"] == 6
    for png in ("transfer_prediction.png", "transfer_regret.png", "transfer_coverage.png"):
        assert (tmp_path / png).stat().st_size > 5000, png
    assert line["carangiform4/complete"]["median_err_cal"] == after["median_abs_error"]
    # a second run takes every stage from parts/ and gives the same numbers
    again = _run(tmp_path)
    assert again["carangiform4/complete"] == line["carangiform4/complete"]
    stages = json.loads((tmp_path / "transfer.json").read_text())["stage_seconds"]
    assert stages and all(v == 0 for v in stages.values()), stages
