import json
import subprocess
import sys

import pytest

from validation.cli import main


def test_limit_cycle_json(capsys, vhop_lc):
    assert main(["limit-cycle", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    for key in ("period", "state0", "events", "apex_height", "floquet_multipliers",
                "spectral_radius", "stable", "orbit", "residual"):
        assert key in rep
    assert rep["orbit"] == "hopping" and rep["stable"] and rep["residual"] < 1e-10
    assert len(rep["state0"]) == 4
    assert [e["kind"] for e in rep["events"]] == ["liftoff", "touchdown"]
    # the same orbit as the Python API (a second solve from the same guess)
    assert rep["events"][0]["time"] == pytest.approx(vhop_lc.events[0][1], abs=1e-12)
    assert rep["events"][1]["phase"] == pytest.approx(vhop_lc.events[1][1] / 0.33, abs=1e-12)


def test_limit_cycle_without_hopping_exits_nonzero(capsys):
    assert main(["limit-cycle", "--a", "40", "--json"]) == 1
    rep = json.loads(capsys.readouterr().out)
    assert rep["orbit"] == "stance-only"


def test_limit_cycle_plot_and_sweep(tmp_path, capsys):
    png = tmp_path / "orbit.png"
    assert main(["limit-cycle", "--plot", str(png)]) == 0
    assert png.stat().st_size > 10000
    sweep_png = tmp_path / "sweep.png"
    assert main(["limit-cycle", "--sweep", "a=70:80:3", "--json", "--plot", str(sweep_png)]) == 0
    rows = json.loads(capsys.readouterr().out.splitlines()[-1])["rows"]
    assert [r["value"] for r in rows] == [70.0, 75.0, 80.0]
    assert all(r["hopping"] for r in rows)
    assert sweep_png.stat().st_size > 5000


@pytest.mark.parametrize("argv, message", [
    (["limit-cycle", "--k", "-5"], "k=-5.0 must be"),
    (["limit-cycle", "--sweep", "a=1:2"], "NAME=START:STOP:N"),
    (["limit-cycle", "--sweep", "q=1:2:3"], "must be one of"),
])
def test_bad_options_are_refused(argv, message):
    proc = subprocess.run([sys.executable, "-m", "validation.cli", *argv],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert message in proc.stderr
