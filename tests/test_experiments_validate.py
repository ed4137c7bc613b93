"""experiments/validate_multibody.py runs end to end under --quick and writes what it says.

The quick numbers check the plumbing (short MuJoCo runs, multibody relaxed without its Newton
steps), not the agreement of the models: that is the full run's job.
"""

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ENV = dict(os.environ)  # the run's shared compilation cache (conftest)
MODEL_KEYS = {"multibody": ("speed_m_s", "heading_rate_rad_s", "yaw_recoil_rad", "power_W", "ok"),
              "mujoco": ("speed_m_s", "heading_rate_rad_s", "yaw_recoil_rad", "power_W", "tracking_rms_deg",
                         "phase_lag_deg", "torque_peak_Nm", "converged", "warnings")}


def _finite(values):
    flat = values if isinstance(values, list) else [values]
    return all(isinstance(v, (int, float)) and math.isfinite(v) for v in flat)


@pytest.mark.slow
def test_validate_multibody_quick_writes_its_json_and_figures(tmp_path):
    r = subprocess.run([sys.executable, str(ROOT / "experiments" / "validate_multibody.py"), "--quick", "--out",
                        str(tmp_path)], cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    doc = json.loads((tmp_path / "validate_multibody.json").read_text())
    assert doc["quick"] is True and doc["target_rank_correlation"] == 0.8
    assert set(doc) >= {"mujoco", "robots", "pooled", "target_met", "seconds"}
    assert doc["mujoco"]["version"] and doc["mujoco"]["added_mass"] == "complete"
    assert set(doc["robots"]) == {"paper_serial", "fish4"}
    for name, robot in doc["robots"].items():
        assert len(robot["points"]) == 3, name
        for p in robot["points"]:
            for model, keys in MODEL_KEYS.items():
                for key in keys:
                    assert key in p[model], (name, model, key)
                for key in ("speed_m_s", "heading_rate_rad_s", "power_W", "yaw_recoil_rad"):
                    assert _finite(p[model][key]), (name, model, key, p[model][key])
            assert _finite(p["mujoco"]["tracking_rms_deg"]) and _finite(p["mujoco"]["torque_peak_Nm"])
            assert _finite(p["joint_amplitude_deg"]) and len(p["joint_amplitude_deg"]) == len(robot["geometry_mm"]
                                                                                                   ["lengths"]) - 1
            # the reactive model needs a chain preset: the paper's robot has one, the fish-like one does not
            assert (p["reactive"]["speed_m_s"] is None) == (name == "fish4")
            if name == "paper_serial":
                assert _finite(p["reactive"]["speed_m_s"])
        st = robot["stats"]
        rank = st["rank"]["multibody_vs_mujoco"]
        assert rank is not None and -1 <= rank["rho"] <= 1 and rank["n"] == 3
        assert _finite([st["ratio"]["mujoco_over_multibody"][k] for k in ("median", "min", "max")])
        assert (st["rank"]["multibody_vs_reactive"] is None) == (name == "fish4")
    pooled = doc["pooled"]["rank"]["multibody_vs_mujoco"]
    assert pooled["n"] == 6 and -1 <= pooled["rho"] <= 1
    assert isinstance(doc["target_met"], bool)
    for png in ("validate_multibody_speed.png", "validate_multibody_scatter.png"):
        assert (tmp_path / png).stat().st_size > 5000, png
    assert "Spearman" in r.stdout and "multibody_vs_mujoco" in r.stdout
    assert not list(tmp_path.glob("*.tmp*"))
