import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

NB = Path(__file__).resolve().parent.parent / "notebooks"
sys.path.insert(0, str(NB))
import sync  # noqa: E402

SCRIPTS = sorted(NB.glob("[0-9][0-9]_*.py"))


@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: p.stem)
def test_notebook_is_in_sync_with_its_script(script):
    nb = json.loads(script.with_suffix(".ipynb").read_text())
    assert nb == json.loads(json.dumps(sync.notebook(script.read_text()))), \
        f"run python notebooks/sync.py after editing {script.name}"


@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: p.stem)
def test_notebook_runs_at_quick_settings(script, tmp_path):
    env = dict(os.environ, VHOP_QUICK="1", MPLBACKEND="Agg", VHOP_OUT=str(tmp_path / "out"))
    proc = subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
