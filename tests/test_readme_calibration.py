"""The README's calibration block ("Your robot's water: tank trials, calibration, ...") runs as
written in an empty folder, MuJoCo rehearsing the trials a tank would measure."""

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SECTION = "## Your robot's water: tank trials, calibration, the next trials, robust gaits"


def readme_block() -> str:
    """The first ```bash block of the README's calibration section, as written."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    start = text.index(SECTION)
    end = text.find("\n## ", start + len(SECTION))
    found = re.search(r"```bash\n(.*?)```", text[start:end], re.S)
    assert found, "the calibration section has no ```bash block"
    return found.group(1)


def test_the_block_starts_from_files_it_makes_itself():
    lines = [line for line in readme_block().splitlines() if line.strip()]
    assert lines[0].startswith("diffgait robot show ") and "> myfish.toml" in lines[0]
    made = set()
    for line in lines:
        cmd = line.split("#")[0]
        for used in re.findall(r"--(?:robot|trials) (\S+)", cmd):
            assert used in made, f"{used} is used before the block makes it: {line}"
        made.update(re.findall(r"(?:--out |> )(\S+)", cmd))
    assert {"plan.csv", "trials.csv", "myfish_calibrated.toml"} <= made
    assert any("--engine mujoco" in line and "--trials" in line for line in lines)  # the tank's stand-in


@pytest.mark.slow
def test_the_readme_calibration_block_runs_as_written(tmp_path):
    block = readme_block()
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}"}
    assert shutil.which("diffgait", path=env["PATH"]), "the diffgait command is not installed"
    run = subprocess.run(["bash", "-e", "-o", "pipefail", "-c", block], cwd=tmp_path, env=env, capture_output=True,
                         text=True, timeout=1500)
    assert run.returncode == 0, run.stderr[-3000:]
    for name in ("myfish.toml", "plan.csv", "trials.csv", "myfish_calibrated.toml", "cal.png", "next.csv"):
        assert (tmp_path / name).stat().st_size > 0, name
    from diffgait import robots, trials

    calibrated = robots.load(tmp_path / "myfish_calibrated.toml")
    cal = calibrated.calibration
    assert cal is not None and cal.trials == 8 and cal.prior_width == 3.0
    assert set(cal.held) < set(cal.parameters)  # the trials determined something; the rest is said
    assert len(trials.read(tmp_path / "trials.csv").trials) == 8
