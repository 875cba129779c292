"""The distribution installs and works from outside the checkout."""

import os
import subprocess
import sys
from pathlib import Path

from cli_helpers import source_copy

ROOT = Path(__file__).resolve().parent.parent


def test_installed_packages_import_and_run_from_elsewhere(tmp_path):
    target = tmp_path / "site"
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps",
         "--target", str(target), str(source_copy(tmp_path))],
        check=True, capture_output=True, text=True,
    )
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = {**os.environ, "PYTHONPATH": str(target)}
    code = (
        "import icarl, sim, hardware, sim.models, importlib.resources as r;"
        "print(icarl.__file__); print(sim.__file__); print(hardware.__file__);"
        "print(sorted(p.name for p in r.files('sim.models').iterdir()))"
    )
    r = subprocess.run([sys.executable, "-c", code], cwd=elsewhere, env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    for line in lines[:3]:
        assert line.startswith(str(target)), line
    shipped = eval(lines[3])
    for model in sorted(p.name for p in (ROOT / "models").glob("*.xml")):
        assert model in shipped
    run = subprocess.run([str(target / "bin" / "icarl"), "train", "--trials", "3", "--size", "3",
                          "--out", str(elsewhere / "run"), "--no-progress"],
                         cwd=elsewhere, env=env, capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    assert (elsewhere / "run" / "summary.json").exists()
