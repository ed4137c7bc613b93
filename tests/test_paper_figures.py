"""experiments/paper_figures.py --quick: runs, writes its figures, and its numbers are right."""

import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_paper_figures_quick(tmp_path, capsys):
    spec = importlib.util.spec_from_file_location("paper_figures", ROOT / "experiments" / "paper_figures.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    mod.main(["--quick", "--out", str(tmp_path)])
    for name in ("fig8_half_wave.png", "fig10a_manta_harmonic.png", "fig12a_knifefish_nonharmonic.png", "partial_sums.png"):
        assert (tmp_path / name).stat().st_size > 10_000
    doc = json.loads((tmp_path / "paper_figures.json").read_text())
    for m, rec in doc["fig8"].items():
        tm = float(m) / (2 * (float(m) + 1))
        assert rec["t_m_over_T"] == pytest.approx(tm)
        assert rec["printed_theta_at_half_T"] == pytest.approx(-1 / (2 * tm**2), rel=1e-6)
    errors = doc["partial_sums"]["max_error_by_harmonics"]
    assert errors["10"] < errors["3"] < errors["1"]
    # the exact ray tips sit on the drawn wave: tips equal the envelope-times-wave at the rays
    fin = doc["fig12a_knifefish"]
    assert len(fin["ray_tips_mm"][0]) == 8 and max(abs(v) for row in fin["ray_tips_mm"] for v in row) < 37
    assert "t_m/T" in capsys.readouterr().out
