"""The experiments' stage cache: each stage's result kept as JSON under a hash of its inputs, so a
stopped run resumes where it stopped (the same command again), and a changed input reruns only
the stages it feeds."""

from __future__ import annotations

import hashlib
import json
import time
from pathlib import Path

from diffgait._io import atomic_write_text, finite_json

__all__ = ["Parts"]


class Parts:
    """Each stage's result as JSON in ``folder``, named by the stage and a hash of its inputs."""

    def __init__(self, folder: Path):
        self.folder = Path(folder)
        self.seconds = {}  # stage -> seconds it took in this run (0 where it was kept from an earlier one)
        self.folder.mkdir(parents=True, exist_ok=True)

    def get(self, name: str, key: dict, make):
        digest = hashlib.sha256(json.dumps(key, sort_keys=True, default=str).encode()).hexdigest()[:16]
        path = self.folder / f"{name}_{digest}.json"
        if path.exists():
            self.seconds[name] = 0.0
            return json.loads(path.read_text())
        t0 = time.time()
        value = make()
        self.seconds[name] = round(time.time() - t0, 1)
        atomic_write_text(path, json.dumps(finite_json(value), allow_nan=False) + "\n")
        return json.loads(path.read_text())
