"""experiments/paths.py runs end to end under --quick, writes what it says, and resumes from its
kept stages (the numbers check the plumbing and the frame, not how good a few Adam steps are)."""

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _run(out):
    r = subprocess.run([sys.executable, str(ROOT / "experiments" / "paths.py"), "--quick", "--out", str(out)],
                       cwd=ROOT, env=dict(os.environ), capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-2000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_paths_quick_plans_swims_and_follows_the_turn(tmp_path):
    line = _run(tmp_path)
    doc = json.loads((tmp_path / "paths.json").read_text())
    t = doc["robots"]["carangiform4"]["tasks"]["turn90"]
    L = doc["robots"]["carangiform4"]["body_length_mm"]
    (w,) = t["task"]["waypoint"]
    assert (w["x_mm"], w["y_mm"], w["heading_deg"]) == (2 * L, 2 * L, 90.0)
    # the plan is a schedule file that turns left (the waypoint is to the left): y and heading rise
    assert (tmp_path / "carangiform4_turn90_plan.toml").read_text() == t["planned"]["plan_toml"]
    for key in ("planned", "open_loop_mujoco", "closed_loop_multibody", "closed_loop_mujoco"):
        p = t[key]["path"]
        assert p["x_m"][0] == pytest.approx(0, abs=1e-9) and p["y_m"][0] == pytest.approx(0, abs=1e-9), key
        assert p["y_m"][-1] > 0, key
    # the planned miss is the verification run's closest approach, in body lengths
    (m,) = t["planned"]["misses"]
    assert m["miss_L"] == pytest.approx(m["miss_mm"] / L)
    assert math.hypot(m["closest_x_mm"] - w["x_mm"], m["closest_y_mm"] - w["y_mm"]) == pytest.approx(m["miss_mm"])
    # the closed loop in the model reaches the waypoint within its radius (half a body length)
    (c,) = t["closed_loop_multibody"]["waypoints"]
    assert c["reached_s"] is not None and c["miss_L"] <= 0.5
    assert line["carangiform4/turn90"]["planned_miss_L"] == m["miss_L"]
    assert (tmp_path / "paths_carangiform4.png").stat().st_size > 5000
    again = _run(tmp_path)
    assert again["carangiform4/turn90"] == line["carangiform4/turn90"]
    stages = json.loads((tmp_path / "paths.json").read_text())["stage_seconds"]
    assert stages and all(v == 0 for v in stages.values()), stages
