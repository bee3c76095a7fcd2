import json
import os
import re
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


# 03 reads the suite's quick reproduction: run it in the worker that makes it (pytest-xdist)
RUNS = [pytest.param(s, marks=pytest.mark.xdist_group("quick_reproduction"))
        if s.stem == "03_validation" else s for s in SCRIPTS]


@pytest.mark.parametrize("script", RUNS, ids=lambda p: p.stem)
def test_notebook_runs_at_quick_settings(script, tmp_path, request):
    out = tmp_path / "out"
    if script.stem == "03_validation":
        # it runs the quick reproduction with resume: reuse the suite's, do not redo it
        out = request.getfixturevalue("quick_reproduction")[0]
    env = dict(os.environ, VHOP_QUICK="1", MPLBACKEND="Agg", VHOP_OUT=str(out))
    proc = subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    check = NUMBERS.get(script.stem)
    if check:
        check(proc.stdout)


def _identification_numbers(stdout):
    # quick settings: 6 s jump-free chirps, n_h = 11; measured 3.11 % at 1 Hz
    # and 3.15 % median relative error of G_0 against the model-based HTF
    e = float(re.search(r"1 Hz sinusoid: E_rms = ([0-9.]+) %", stdout).group(1))
    assert 1.0 < e < 5.0, e
    g0 = float(re.search(r"k = \+0: median relative error ([0-9.]+) %", stdout).group(1))
    assert g0 < 6.0, g0


def _validation_numbers(stdout):
    # the layouts table of the quick reproduction: gaps beat the paper's layout at 1 Hz
    one_hz = {m.group(1): float(m.group(2)) for m in
              re.finditer(r"^(\S+)\s+1 Hz\s+([0-9.]+) %", stdout, flags=re.M)}
    assert one_hz["jump-free-gaps"] < one_hz["paper"], one_hz


def _own_model_numbers(stdout):
    # the bouncing ball: impact phase and fold against their closed forms (printed to 12 and
    # 6 digits); the truncated HTF's error falls like 1/sqrt(n_h), as a jump of the output
    # perturbation at the impact makes the harmonics decay like 1/k (measured 30.2 % at
    # n_h 5, 14.4 % at 21: ratio 2.09, sqrt(21/5) = 2.05)
    phase, closed = re.search(r"phase ([0-9.]+) rad, closed form ([0-9.]+) rad", stdout).groups()
    assert abs(float(phase) - float(closed)) < 1e-9
    fold = float(re.search(r"A = ([0-9.]+) m: fold", stdout).group(1))
    assert abs(fold - float(re.search(r"closed-form fold: A = ([0-9.]+) m", stdout).group(1))) < 2e-5
    assert "period-doubling on the 1-period orbit" in stdout
    e = {int(n): float(v) for n, v in re.findall(r"n_h = +(\d+): 1 Hz sinusoid: E_rms = ([0-9.]+) %", stdout)}
    assert 1.6 < e[5] / e[21] < 2.6, e
    g0 = float(re.search(r"k = \+0: median relative error ([0-9.]+) %", stdout).group(1))
    assert g0 < 5.0, g0


def _measured_record_numbers(stdout):
    # quick settings: a 60 s multisine (27 lines, one 39.6 s block) on the hidden hopper at
    # output SNR 1000; judged over 30-50 s of a 60 s sinusoid, against the hopper's own
    # noise-free response: measured 0.54 % at 1 Hz (0.52 % at the full 440 s)
    assert "1 steady block(s)" in stdout and "limited by" in stdout
    e = float(re.search(r"E_rms = ([0-9.]+) % over 20000 samples", stdout).group(1))
    assert e < 1.5, e
    # the log as it comes (a drifting sensor, a sagging drive, 400 samples dropped): the
    # drift named with the orbit's own change, the gaps counted, the 1 Hz prediction on the
    # robot at the log's middle within 1.5 times the clean log's on the full robot (quick:
    # measured 0.54 / 0.69 %; at 440 s 0.52 / 0.66 %, and 1.00 % against the full drive)
    assert "drift: a slow drift of" in stdout and "400 samples missing" in stdout
    assert "the orbit itself changed" in stdout
    clean, raw = (float(v) for v in re.search(
        r"E_rms: ([0-9.]+) % from the clean log, ([0-9.]+) % from the log as it comes", stdout).groups())
    assert raw < 1.5 * clean, (clean, raw)


def _design_numbers(stdout):
    # the period-doubling curve over the map's periods: a multiplier -1 at each (its
    # location against one-parameter bisection is in test_limit_cycle)
    mus = [float(m) for m in re.findall(r"period-doubling at T = [0-9.]+ s: a = [0-9.]+ N, "
                                         r"multiplier (-[0-9.]+)", stdout)]
    assert len(mus) == 2 and all(abs(m + 1) < 1e-8 for m in mus), mus


def _closed_loop_numbers(stdout):
    # the 440 s, 80 Hz multisine noise-free, u[n] = -K y[n-1] at 1 kHz: the critical gains from
    # the identified HTF against the simulated loop's (measured -0.30 % at +1, -0.23 % at -1),
    # the closed loop's response at 60 % of the +1 gain (measured 0.03 / 0.41 / 0.65 %)
    errs = {m: float(e) for m, e in re.findall(r"multiplier ([+-]1): simulated .*: ([+-][0-9.]+) %",
                                               stdout)}
    assert set(errs) == {"+1", "-1"} and all(abs(e) < 1.0 for e in errs.values()), errs
    e = [float(v) for v in re.findall(r"Hz reference: E_rms = ([0-9.]+) %", stdout)]
    assert len(e) == 3 and max(e) < 1.0, e


def _own_time_numbers(stdout):
    # the hopper that keeps its own time: the trivial multiplier 1, the phase response against
    # simulated impulses (2 % asked, measured 1e-4 %), the model-based HTF's sinusoids
    # (quick, n_h 21: measured 0.025 / 0.092 / 0.24 %) and its prediction in time
    assert re.search(r"trivial multiplier 1\.0000000000", stdout)
    e = float(re.search(r"simulated impulses within ([0-9.e+-]+) %", stdout).group(1))
    assert e < 2.0, e
    errs = [float(v) for v in re.findall(r"Hz sinusoid: E_rms = ([0-9.]+) %", stdout)]
    assert len(errs) == 3 and max(errs) < 1.0, errs
    e = float(re.search(r"predicted in time: .* ([0-9.]+) % without", stdout).group(1))
    assert e < 1.0, e
    # identified through the phase from the 440 s multisine: noise-free, b_1 measured 2.0 %
    # from the model's and E_rms 0.97 / 0.31 / 0.35 % at 0.2 / 0.5 / 1 Hz (2 % asked); with
    # 1 mN of process noise b_1 2.3 % (10 % asked)
    found = re.findall(r"process noise ([0-9.]+) mN rms: .* ([0-9.]+) % from the model's; "
                       r"identified E_rms ([0-9.]+) / ([0-9.]+) / ([0-9.]+) %", stdout)
    (_, b1, *errs), (_, b1_noisy, *_) = [[float(v) for v in f] for f in found]
    assert b1 < 10 and max(errs) < 2.0 and b1_noisy < 10, found
    # the phase the input does not explain: no walk without noise, the disturbance's with it
    said = re.findall(r"phase not explained by the input: .*; (no disturbance|a disturbance)", stdout)
    assert said == ["no disturbance", "a disturbance"], said


NUMBERS = {"01_limit_cycle_design": _design_numbers, "02_identification": _identification_numbers, "03_validation": _validation_numbers,
           "04_your_own_model": _own_model_numbers, "05_measured_record": _measured_record_numbers,
           "06_own_time": _own_time_numbers, "07_closed_loop": _closed_loop_numbers}
