"""The benchmark and the optimisation experiments run end to end under --quick.

Speed targets are not asserted here (benchmarks report them; these machines are noisy): the
tests check that every figure is present and finite, that the fast formulations agree with the
reference, and that the optimised gaits beat the analytic baseline within their limits.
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

BENCH_KEYS = ("table_sets_per_s", "numpy_sets_per_s", "table_over_numpy", "roofline_fraction",
              "grad_over_forward", "scan_steps_per_s", "python_steps_per_s", "compile_s_first",
              "compile_s_cached")


def _run(script, out, *extra):
    r = subprocess.run([sys.executable, str(ROOT / "experiments" / script), "--quick", "--out", str(out), *extra],
                       cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    return r.stdout


@pytest.mark.slow
def test_bench_quick_prints_one_json_line(tmp_path):
    stdout = _run("bench.py", tmp_path, "--json")
    doc = json.loads(stdout.strip().splitlines()[-1])
    for key in BENCH_KEYS:
        assert math.isfinite(doc[key]) and doc[key] > 0, key
    assert doc["table_over_numpy"] == pytest.approx(doc["table_sets_per_s"] / doc["numpy_sets_per_s"])
    assert doc["grad_finite"] is True
    for method, by_dtype in doc["table_methods"].items():
        assert by_dtype["float64"]["max_abs_err_rad"] < 1e-12, method
        assert by_dtype["float32"]["max_abs_err_rad"] < 1e-5, method
    assert (tmp_path / "bench.json").exists() and (tmp_path / "bench.png").stat().st_size > 5000


@pytest.mark.slow
def test_bench_only_runs_the_sections_named_and_reports_their_targets(tmp_path):
    stdout = _run("bench.py", tmp_path, "--json", "--only", "grad,scan")
    doc = json.loads(stdout.strip().splitlines()[-1])
    assert doc["sections"] == ["grad", "scan"] and set(doc["section_s"]) == {"grad", "steps"}
    assert doc["scan_over_python"] == pytest.approx(doc["scan_steps_per_s"] / doc["python_steps_per_s"])
    assert set(doc["targets"]) == {"grad_over_forward", "scan_over_python"} and "table_sets_per_s" not in doc
    r = subprocess.run([sys.executable, str(ROOT / "experiments" / "bench.py"), "--only", "tabels"], cwd=ROOT,
                       env=ENV, capture_output=True, text=True, timeout=120)
    assert r.returncode != 0 and "'tabels' is not a section" in r.stderr and len(r.stderr.strip().splitlines()) == 1


@pytest.mark.slow
@pytest.mark.parametrize("script,name", [("optimise_knifefish.py", "optimise_knifefish"),
                                         ("optimise_manta.py", "optimise_manta")])
def test_optimisation_experiments_beat_the_analytic_gait(tmp_path, script, name):
    _run(script, tmp_path)
    doc = json.loads((tmp_path / f"{name}.json").read_text())
    assert doc["runs"]
    for key, run in doc["runs"].items():
        assert run["optimised"] >= run["baseline"] - 1e-9, key
        assert run["constraints"]["satisfied"], key
        lo, hi = run["params"]["bounds"]["m"]
        assert run["params"]["m"] is None or lo <= run["params"]["m"] <= hi
    assert (tmp_path / f"{name}.png").stat().st_size > 5000
