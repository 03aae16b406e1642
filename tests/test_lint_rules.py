"""The purity rule of SPEC §5.1, as ruff enforces it: calib/ and gait/ never import rerun."""

import subprocess
import sys
from pathlib import Path

import pytest

PROJECT_ROOT = Path(__file__).resolve().parents[1]
RUFF = Path(sys.executable).parent / "ruff"


def ruff_on(source: str, filename: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(RUFF), "check", "--stdin-filename", filename, "--select", "TID251", "-"],
        input=source, capture_output=True, text=True, cwd=PROJECT_ROOT, timeout=60,
    )


@pytest.mark.parametrize("package", ["calib", "gait"])
@pytest.mark.parametrize("source", ["import rerun\n", "from rerun.chunk import RrdReader\n",
                                    "import rerun.blueprint as rrb\n"])
def test_rerun_is_banned_in_pure_packages(package, source):
    result = ruff_on(source, f"{package}/new_module.py")
    assert result.returncode == 1 and "TID251" in result.stdout


def test_rerun_is_allowed_in_kviz():
    assert ruff_on("import rerun\n", "kviz/new_module.py").returncode == 0
