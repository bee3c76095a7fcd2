"""Identification through the phase (issue 33 item 4): the pieces against analytic values,
and the README loop on the hopper that restarts its drive at touchdown against the
simulator's sinusoid responses and the model's phase response."""
import re

import numpy as np
import pytest

from estimation import HTF
from estimation.own_phase import (cycle_spline, orbit_fourier, touchdowns_from_contact,
                                  track_phase)
from estimation.record import RecordError
from validation import sinusoid_test
from validation.cli import main
from validation.vhop_data import hopping_orbit, vhop_response
from vhop_casadi import VhopParams, phase_response

pytestmark = pytest.mark.xdist_group("own_time")

T = 0.33


def test_orbit_fourier_recovers_a_trigonometric_polynomial_from_irregular_samples():
    rng = np.random.default_rng(3)
    s = np.sort(rng.uniform(0, 40 * T, 5000))
    c = np.zeros(9, complex)
    c[5:] = rng.normal(size=4) + 1j * rng.normal(size=4)
    c[4] = 0.7
    c[:4] = np.conj(c[5:][::-1])
    y = sum(c[m + 4] * np.exp(1j * m * 2 * np.pi / T * s) for m in range(-4, 5)).real
    # least squares on more harmonics than the function has: the extra ones are 0
    np.testing.assert_allclose(orbit_fourier(s, y, T, 6)[2:-2], c, rtol=0, atol=1e-11)


def test_cycle_spline_is_the_b_spline_of_the_cycles():
    # a line is reproduced exactly, and a sinusoid of omega rad per cycle is (2 + cos
    # omega) / 3 of itself at the cycles (the B-spline's weights 1/6, 4/6, 1/6), both away
    # from the ends' repeated values (2 cycles)
    n = np.arange(200)
    fine = cycle_spline(0.3 + 0.01 * n, upsample=8)
    x = np.arange(len(fine)) / 8
    inner = (x > 3) & (x < 196)
    np.testing.assert_allclose(fine[inner], 0.3 + 0.01 * x[inner], rtol=0, atol=1e-12)
    omega = 2 * np.pi * 0.05
    at_cycles = cycle_spline(np.sin(omega * n + 0.4), upsample=8)[::8]
    np.testing.assert_allclose(at_cycles[3:-3], (2 + np.cos(omega)) / 3 * np.sin(omega * n[3:-3] + 0.4),
                               rtol=0, atol=1e-12)


def test_touchdowns_from_contact_and_its_refusals():
    t = np.arange(1000) / 1000.0
    c = np.zeros(1000)
    for a in (0, 330, 660, 990):
        c[a:a + 100] = 1
    # the event lies in the step before the first sample in contact: its middle
    np.testing.assert_allclose(touchdowns_from_contact(t, c), [0.3295, 0.6595, 0.9895], atol=1e-12)
    with pytest.raises(RecordError, match=r"contact must be 0 \(flight\) or 1.*0.5"):
        touchdowns_from_contact(t, np.where(t > 0.5, 0.5, c))
    with pytest.raises(RecordError, match="shows 0 touchdowns"):
        touchdowns_from_contact(t, np.zeros(1000))


def test_track_phase_finds_a_known_phase_of_a_known_orbit():
    # y(t) = y_lc(t + phi(t)): the tracked phase is phi (its mean taken off: no contact
    # column fixes the phase's origin), to what the per-cycle values and their B-spline
    # leave of a slow phase: its change within a cycle, (omega T)^2 / 6 of it
    fs = 1000.0
    t = np.arange(int(120 * fs)) / fs
    phi = 2e-3 * np.sin(2 * np.pi * 0.02 * t) + 5e-4 * np.sin(2 * np.pi * 0.06 * t + 1)
    s = t + phi
    orbit = lambda x: 0.1 * np.cos(2 * np.pi * x / T) + 0.03 * np.sin(4 * np.pi * x / T + 0.3)  # noqa: E731
    track = track_phase(t, orbit(s), T)
    assert track.source == "output"
    inner = (t > 5) & (t < 115)
    got = track.phase(track.retime(t[inner]))
    want = phi[inner] - np.mean(phi)
    assert np.max(np.abs(got - want - np.mean(got - want))) < 4e-6  # the bound: 1.9e-6
    assert abs(np.mean(got - want)) < 2e-5
    # a deviation, not the raw output, has no orbit to track
    with pytest.raises(RecordError, match="give the raw output"):
        track_phase(t, orbit(s) - orbit(t), T)


@pytest.fixture(scope="module")
def autonomous_record(tmp_path_factory):
    """The README loop's files: ``vhop excite``'s 440 s multisine and the hopper's raw
    height with a contact column, as a robot would log them."""
    d = tmp_path_factory.mktemp("own_phase")
    assert main(["excite", "--excitation", "multisine", "--period", str(T), "--fs", "1000",
                 "--duration-s", "440", "--out", str(d / "u.csv")]) == 0
    t, u = np.loadtxt(d / "u.csv", delimiter=",", skiprows=1, unpack=True)
    params = VhopParams(clock="touchdown")
    model, _ = hopping_orbit(params)
    _, traj = vhop_response(u, fs=1000.0, params=params)
    h = traj.x @ model.output_row
    contact = (traj.mode == traj.mode_names.index("stance")).astype(int)
    np.savetxt(d / "rec.csv", np.c_[t, u, h, contact], delimiter=",", header="t,u,y,contact",
               comments="", fmt=["%.6f", "%.17g", "%.17g", "%d"])
    return d


def test_identified_through_the_phase_predicts_the_autonomous_hopper(autonomous_record, capsys):
    d = autonomous_record
    assert main(["identify", "--data", str(d / "rec.csv"), "--design", str(d / "u.json"),
                 "--clock", "touchdown", "--n-harmonics", "21", "--out", str(d / "htf.npz"),
                 "--quiet"]) == 0
    out = capsys.readouterr().out
    moved = float(re.search(r"phase \(contact, 1333 touchdowns\): it moved by ([0-9.]+) ms", out).group(1))
    assert 6.5 < moved < 7.5, moved  # the input's doing (the model-based phase moves alike)
    assert "no disturbance shows" in out  # noise-free: what the input leaves is the model's error
    htf = HTF.load(d / "htf.npz")
    params = VhopParams(clock="touchdown")
    # judged as issue 33 says: steady state over [20, 86) s, the T-periodic part left out;
    # measured 0.97 / 0.31 / 0.35 %, the model-based HTF's own 0.03 / 0.09 / 0.24 %; the
    # issue asks 2 %
    errors = [sinusoid_test(htf, f, params=params).e_rms_percent for f in (0.2, 0.5, 1.0)]
    assert max(errors) < 2.0, errors
    # the phase response's coefficient b_1 (its pole at 3.03 Hz in the 4.6 Hz band) against
    # the model's phase response curve times the input's direction; measured 2.2 % apart
    _, own = hopping_orbit(params)
    prc = phase_response(own, 400)
    tau = prc.time_since_reset_s
    b1 = np.mean(prc.phase_shift_s_per_Ns * np.exp(-1j * 2 * np.pi / T * tau))
    L = len(htf.marginal.b) // 2
    assert abs(htf.marginal.b[L + 1] / b1 - 1) < 0.04
    assert abs(htf.marginal.b[L]) < 0.01 * abs(b1)  # b_0: this hopper's period ignores a constant force


def test_own_time_identification_refuses_what_it_cannot_use(autonomous_record, tmp_path, capsys):
    d = autonomous_record
    for argv, said in ((["identify", "--clock", "touchdown"], "identifies a measured record"),
                       (["identify", "--data", str(d / "rec.csv"), "--data", str(d / "rec.csv"),
                         "--period", str(T), "--clock", "touchdown"], "takes one --data record"),
                       (["identify", "--data", str(d / "rec.csv"), "--period", str(T),
                         "--phi-td", "1.0"], "--phi-td does not apply with --clock time")):
        with pytest.raises(SystemExit):
            main(argv + ["--out", str(tmp_path / "h.npz")])
        assert said in capsys.readouterr().err
