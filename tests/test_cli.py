import json
import subprocess
import sys

import numpy as np
import pytest

from conftest import period_doubling_residual
from validation.cli import main


def test_limit_cycle_json(capsys, vhop_lc):
    assert main(["limit-cycle", "--json"]) == 0
    cap = capsys.readouterr()
    rep = json.loads(cap.out)
    for key in ("period", "state0", "events", "apex_height", "floquet_multipliers",
                "spectral_radius", "stable", "orbit", "residual"):
        assert key in rep
    assert rep["orbit"] == "hopping" and rep["stable"] and rep["residual"] < 1e-10
    assert len(rep["state0"]) == 4
    assert [e["kind"] for e in rep["events"]] == ["liftoff", "touchdown"]
    assert {f["orbit"] for f in rep["attractors"]} == {"hopping", "stance-only"}
    assert "coexisting attractors" in cap.err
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
    out = json.loads(capsys.readouterr().out.splitlines()[-1])
    rows = out["rows"]
    assert out["bifurcations"] == []  # 70-80 N: stable hopping throughout
    assert all(r["periods"] == 1 for r in rows)
    assert [r["value"] for r in rows] == [70.0, 75.0, 80.0]
    assert all(r["hopping"] for r in rows)
    # at 75 N the slow pair of test_multipliers_match_finite_difference_stroboscopic_map:
    # |mu| = |0.16035 + 0.83261j| = 0.84792
    assert rows[1]["spectral_radius"] == pytest.approx(0.84792, abs=1e-4)
    assert sweep_png.stat().st_size > 5000


@pytest.mark.parametrize("argv, message", [
    (["limit-cycle", "--k", "-5"], "k=-5.0 must be"),
    (["limit-cycle", "--sweep", "a=1:2"], "NAME=START:STOP:N"),
    (["limit-cycle", "--sweep", "q=1:2:3"], "must be one of"),
    (["limit-cycle", "--periods", "0"], "--periods 0 must be >= 1"),
    (["limit-cycle", "--map", "a=50:50:3", "period=0.3:0.4:2"], "range 50:50 is empty"),
    (["limit-cycle", "--map", "a=50:60:3", "zz=0.3:0.4:2"], "--map parameter 'zz' must be one of"),
    (["identify", "--n-harmonics", "4", "--out", "x.npz"], "--n-harmonics '4' must be an odd integer"),
    (["identify", "--periods", "2", "--out", "x.npz"], "apply to --excitation multisine only"),
    (["identify", "--excitation", "multisine", "--realisations", "0", "--out", "x.npz"],
     "'0' must be an integer >= 1"),
])
def test_bad_options_are_refused(argv, message, capsys):
    with pytest.raises(SystemExit) as ex:
        main(argv)
    assert ex.value.code == 2
    assert message in capsys.readouterr().err


def test_identify_and_predict_on_a_csv_record(tmp_path, capsys):
    # A record of the scalar test system written as CSV, identified from the
    # command line and predicted back: the CLI path a robot's data takes.
    import numpy as np

    import ltp_reference as L
    from estimation import chirp_train

    c = chirp_train(period=L.T, f1_hz=2.0, duration_s=5.0, n_copies=5, fs=100.0)
    y = L.simulate(c.t, c.u)
    csv = tmp_path / "rec.csv"
    np.savetxt(csv, np.c_[c.t, c.u, y], delimiter=",", header="t,u,y", comments="")
    htf = tmp_path / "htf.npz"
    mu = f"{np.exp(-L.A0 * L.T):.12f}"
    assert main(["identify", "--data", str(csv), "--period", str(L.T), "--n-harmonics", "3",
                 "--alpha", "1e-6", "--band-hz", "4", "--floquet-multipliers", mu,
                 "--out", str(htf), "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "training fit E_rms" in out
    pred = tmp_path / "pred.npz"
    assert main(["predict", "--htf", str(htf), "--data", str(csv), "--period", str(L.T),
                 "--out", str(pred)]) == 0
    e = float(capsys.readouterr().out.split("E_rms = ")[1].split(" %")[0])
    with np.load(pred) as f:
        assert set(f.files) == {"t", "y", "yhat", "yhat_std"}
        # noise-free data: the band is the distortion and truncation the residual holds,
        # far below the signal
        assert np.all(f["yhat_std"] >= 0) and np.mean(f["yhat_std"]) < 0.1 * np.std(f["y"])
    # n_h = 3 leaves out harmonics |k| >= 2 (~1 % of this output)
    assert e < 3.0
    # --residues on: the given multiplier's poles get residues, factored by default (the
    # scalar system's one mode), and the fit stays
    assert main(["identify", "--data", str(csv), "--period", str(L.T), "--n-harmonics", "3",
                 "--alpha", "1e-6", "--band-hz", "4", "--floquet-multipliers", mu,
                 "--residues", "on", "--out", str(htf), "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "residues on the Floquet poles, factored as c_m b_(k-m)" in out, out
    assert float(out.split("training fit E_rms = ")[1].split(" %")[0]) < 3.0
    # --window: E_rms over t in [10, 20) s only, 1000 samples at 100 Hz
    assert main(["predict", "--htf", str(htf), "--data", str(csv), "--period", str(L.T),
                 "--window", "10:20", "--out", str(pred)]) == 0
    text = capsys.readouterr().out
    with np.load(pred) as f:
        sel = (f["t"] >= 10) & (f["t"] < 20)
        ref = 100 * np.sqrt(np.mean((f["y"] - f["yhat"])[sel] ** 2) / np.mean(f["y"][sel] ** 2))
    assert "over 1000 samples" in text
    assert float(text.split("E_rms = ")[1].split(" %")[0]) == pytest.approx(ref, abs=1e-3)
    for window, message in (("99:100", "holds no samples"), ("10", "must be START:STOP")):
        with pytest.raises(SystemExit):
            main(["predict", "--htf", str(htf), "--data", str(csv), "--period", str(L.T),
                  "--window", window, "--out", str(pred)])
        assert message in capsys.readouterr().err
    # an HTF file that is not one
    with pytest.raises(SystemExit):
        main(["predict", "--htf", str(csv), "--data", str(csv), "--out", str(pred)])
    assert "rec.csv is not an HTF file" in capsys.readouterr().err


def test_identify_simulated_chirp_with_noise_and_record_out(tmp_path, capsys):
    # the simulated path: --excitation, --duration-s, the SNR flags and --record-out. The noise
    # is measured against the same design without noise: SNR = (rms x / rms noise)^2 (SPEC 6)
    import numpy as np

    from estimation import Record

    common = ["identify", "--excitation", "chirp", "--duration-s", "40", "--n-harmonics", "3",
              "--alpha", "1e-7", "--quiet"]
    assert main(common + ["--record-out", str(tmp_path / "clean.npz"), "--out",
                          str(tmp_path / "h0.npz")]) == 0
    assert main(common + ["--input-snr", "50", "--output-snr", "12.5", "--seed", "4",
                          "--record-out", str(tmp_path / "noisy.npz"), "--out",
                          str(tmp_path / "h1.npz")]) == 0
    clean, noisy = Record.load(tmp_path / "clean.npz"), Record.load(tmp_path / "noisy.npz")
    # two 20 s chirps (and the clean lead-out the simulation adds, under one period)
    assert clean.t[-1] - clean.t[0] == pytest.approx(40.0, abs=0.34)
    np.testing.assert_array_equal(clean.t, noisy.t)
    # 40 000 samples: the variance of white noise is measured to sqrt(2 / N) = 0.7 %
    for x0, x, snr in ((clean.u, noisy.u, 50), (clean.y, noisy.y, 12.5)):
        measured = np.mean(x0 ** 2) / np.mean((x - x0) ** 2)
        assert measured == pytest.approx(snr, rel=0.03)
    assert noisy.metadata["output_snr"] == 12.5 and noisy.metadata["seed"] == 4


def test_htf_theory_refuses_bad_grids(capsys):
    for argv, msg in ((["--n-harmonics", "30"], "n_harmonics=30 must be an odd integer"), (["--band-hz", "0"], "band_hz=0"),
                      (["--df-hz", "-0.1"], "df_hz=-0.1")):
        with pytest.raises(SystemExit) as ex:
            main(["htf-theory", *argv, "--out", "x.npz"])
        err = capsys.readouterr().err
        assert ex.value.code == 2 and msg in err, err


def test_htf_theory_writes_the_htf_layout(tmp_path):
    import numpy as np

    out = tmp_path / "theory.npz"
    assert main(["htf-theory", "--n-harmonics", "3", "--band-hz", "1", "--df-hz", "0.05",
                 "--out", str(out), "--quiet"]) == 0
    with np.load(out) as f:
        assert {"omega", "harmonics", "G", "period"} <= set(f.files)
        assert f["G"].shape == (3, len(f["omega"]))
        np.testing.assert_allclose(np.diff(f["omega"]) / (2 * np.pi), 0.05)


def test_limit_cycle_failure_exits_2(monkeypatch, capsys):
    import vhop_casadi.design as design
    from vhop_casadi import LimitCycleError

    def fail(model, **kw):
        raise LimitCycleError("shooting did not converge: residual 0.3 > 1e-10", 0.3)

    monkeypatch.setattr(design, "find_limit_cycle", fail)
    assert main(["limit-cycle"]) == 2
    err = capsys.readouterr().err
    assert "no limit cycle found" in err and "0.3" in err


def test_identify_empty_csv_is_a_clear_error(tmp_path, capsys):
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    with pytest.raises(SystemExit) as ex:
        main(["identify", "--data", str(empty), "--period", "0.33", "--out", str(tmp_path / "h.npz")])
    assert ex.value.code == 2
    assert "empty.csv: the file is empty" in capsys.readouterr().err


def test_vhop_entry_point_sets_the_process_defaults_before_numpy_loads():
    import os

    from vhop_cli import BLAS_THREAD_VARS, PROCESS_DEFAULTS

    env = {k: v for k, v in os.environ.items() if k not in PROCESS_DEFAULTS}
    env["NUMPY_MADVISE_HUGEPAGE"] = "1"  # the user's own value is kept
    code = ("import vhop_cli, os, sys; print(*(os.environ[v] for v in vhop_cli.BLAS_THREAD_VARS),"
            " os.environ['NUMPY_MADVISE_HUGEPAGE'], 'numpy' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.stdout.split() == ["1"] * len(BLAS_THREAD_VARS) + ["1", "False"], out.stderr
    del env["NUMPY_MADVISE_HUGEPAGE"]
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.stdout.split() == ["1"] * len(BLAS_THREAD_VARS) + ["0", "False"], out.stderr
    assert {"OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"} <= set(BLAS_THREAD_VARS)


def test_limit_cycle_periods_json(capsys):
    assert main(["limit-cycle", "--a", "200", "--periods", "2", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["periods"] == 2 and len(rep["apex_heights"]) == 2
    assert rep["apex_height"] == max(rep["apex_heights"]) and rep["stable"]
    assert rep["period"] == 0.33 and len(rep["events"]) == 4


def test_limit_cycle_map(tmp_path, capsys, reference_apex_m):
    # 2 x 2 map, one worker process: at a = 75 N, T = 0.33 s the drop settles on the stable
    # period-1 hop (apex 0.292160 m by the reference simulator); at a = 200 N on the period-2
    # orbit (apexes 0.26496 and 0.35636 m by long simulation, sampled here at 200 per period)
    png = tmp_path / "map.png"
    rc = main(["limit-cycle", "--map", "a=75:200:2", "period=0.33:0.36:2", "--json",
               "--plot", str(png), "--workers", "1", "--quiet",
               "--curve", "period-doubling", "--at", "a=190"])
    assert rc == 0 and png.stat().st_size > 10_000
    out = json.loads(capsys.readouterr().out)
    # the period-doubling curve over the map's periods: at 0.33 s (189.96 N) a multiplier
    # of the orbit found there on its own is -1, to 5e-3 N of location
    curve = {p["value2"]: p["value"] for p in out["curve"]["points"]}
    assert set(curve) == {0.33, 0.36} and period_doubling_residual(curve[0.33]) < 3e-4
    assert out["parameters"] == ["a", "period"] and len(out["points"]) == 4
    at = {(p["a"], p["period"]): p for p in out["points"]}
    p1, p2 = at[(75.0, 0.33)], at[(200.0, 0.33)]
    assert (p1["orbit"], p1["periods"], p1["stable"]) == ("hopping", 1, True)
    assert p1["period1_apex_height"] == pytest.approx(reference_apex_m, abs=1e-6)
    # the settled drop's apex is sampled at 200 per period: 2e-3 m
    assert p1["apex_height"] == pytest.approx(reference_apex_m, abs=2e-3)
    assert (p2["orbit"], p2["periods"], p2["stable"]) == ("hopping", 2, False)
    assert p2["apex_height"] == pytest.approx(0.35636, abs=2e-3)


def test_identify_simulated_multisine_with_periods_separates_noise(tmp_path, capsys):
    # A 100 s multisine in 2 realisations x 2 blocks with output noise: the default n_h is
    # chosen from the data, noise and distortion come apart, the lines figure is drawn, and
    # the noise part dominates at SNR 12.5 (issue 16)
    out, rec, png = tmp_path / "h.npz", tmp_path / "rec.npz", tmp_path / "lines.png"
    assert main(["identify", "--excitation", "multisine", "--duration-s", "100", "--realisations", "2",
                 "--periods", "2", "--output-snr", "12.5", "--seed", "1", "--out", str(out),
                 "--record-out", str(rec), "--plot-lines", str(png), "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "n_h chosen from the data (lines)" in text and "limited by noise" in text
    from estimation import HTF, Record
    htf = HTF.load(out)
    assert htf.G_std_noise is not None and htf.lines is not None and png.stat().st_size > 0
    assert htf.n_harmonics < 41  # noise hides the small harmonics
    k0 = htf.n_harmonics // 2
    sel = htf.identified[k0]
    assert np.median(htf.G_std_noise[k0, sel]) > np.median(htf.G_std_nonlinear[k0, sel])
    # the record's own period is kept: a different --period is refused, naming both
    with pytest.raises(Exception, match="recorded with period 0.33 s, not the 0.4 s"):
        Record.load(rec, period=0.4)


def test_limit_cycle_basins_and_lyapunov(tmp_path, capsys, reference_apex_m):
    # at the default hopper a 0.02 m drop rests and a 0.1 m drop hops (the coexisting
    # attractors of test_coexisting_attractors_of_the_default_hopper)
    png = tmp_path / "basins.png"
    assert main(["limit-cycle", "--basins", "toe=0.02:0.1:2", "velocity=0:0.5:2", "--json",
                 "--plot", str(png), "--workers", "1", "--quiet"]) == 0
    out = json.loads(capsys.readouterr().out)
    at = {(p["toe"], p["velocity"]): p for p in out["points"]}
    assert at[(0.02, 0.0)]["label"] == "rest" and at[(0.1, 0.0)]["label"] == "period 1"
    assert at[(0.1, 0.0)]["apex_heights"][0] == pytest.approx(reference_apex_m, abs=2e-3)
    assert png.stat().st_size > 5000
    for argv, message in ((["--basins", "toe=0:0.1:2", "velocity=0:1:2"], "must be > 0 (m)"),
                          (["--basins", "a=1:2:2", "velocity=0:1:2"], "parameter 'a' must be one of toe"),
                          (["--basins", "toe=0.1:0.2:2", "velocity=0:1:2", "--sweep", "a=70:80:2"],
                           "give one of --sweep, --map, --basins and --curve")):
        with pytest.raises(SystemExit):
            main(["limit-cycle", *argv])
        assert message in capsys.readouterr().err
    # the exponent of the orbit a drop settles on, beside the monodromy's rate
    assert main(["limit-cycle", "--a", "90", "--lyapunov", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["lyapunov"] == pytest.approx(np.log(rep["spectral_radius"]) / 0.33, abs=0.02)


def test_limit_cycle_curve(capsys):
    assert main(["limit-cycle", "--curve", "period-doubling", "--at", "a=190", "--along",
                 "period=0.33:0.34:2", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["parameters"] == ["a", "period"] and out["kind"] == "period-doubling"
    pts = out["points"]
    assert [p["value2"] for p in pts] == [0.33, 0.34]
    # at 0.33 s (189.96 N) a multiplier of the orbit found there on its own is -1
    assert period_doubling_residual(pts[0]["value"]) < 3e-4
    assert all(abs(p["multiplier"][0] + 1) < 1e-8 and p["residual"] < 1e-10 for p in pts)
    # no hopping orbit at 20 N: nothing to locate, exit 2 with the reason
    assert main(["limit-cycle", "--curve", "fold", "--at", "a=20", "--along", "period=0.33:0.34:2"]) == 2
    assert "no fold found near a=20 at b=0.33" in capsys.readouterr().err
    for argv, message in ((["--curve", "fold", "--at", "a=40"], "--curve needs --at"),
                          (["--curve", "fold", "--at", "a", "--along", "period=0.3:0.4:2"],
                           "must look like NAME=VALUE"),
                          (["--curve", "fold", "--at", "a=40", "--along", "a=30:40:2"],
                           "two parameters, got 'a' twice")):
        with pytest.raises(SystemExit):
            main(["limit-cycle", *argv])
        assert message in capsys.readouterr().err


def test_identify_multisine_rms_shows_distortion_above_noise(tmp_path, capsys):
    # noise-free and at 0.2 N rms (three times the default) the hopper's odd nonlinear
    # distortion stands above the block-to-block noise (numerical only) at most lines
    # (measured: at every line, median 26 times; the limit is truncation at n_h 11)
    out, rec = tmp_path / "h.npz", tmp_path / "rec.npz"
    assert main(["identify", "--excitation", "multisine", "--duration-s", "100", "--periods", "2",
                 "--rms", "0.2", "--n-harmonics", "11", "--out", str(out), "--record-out", str(rec),
                 "--quiet"]) == 0
    capsys.readouterr()
    from estimation import HTF, Record
    r = Record.load(rec)
    a, b = r.steady.windows_s[0]
    sel = (r.t >= a) & (r.t < b)
    assert np.sqrt(np.mean(r.u[sel] ** 2)) == pytest.approx(0.2, rel=1e-9)  # one whole block
    htf = HTF.load(out)
    ok = htf.identified & (htf.G_std_noise > 0)
    assert np.mean(htf.G_std_nonlinear[ok] > htf.G_std_noise[ok]) > 0.8
    with pytest.raises(SystemExit):
        main(["identify", "--excitation", "chirp", "--rms", "0.2", "--out", str(out)])
    assert "--rms apply to --excitation multisine only" in capsys.readouterr().err


def test_importing_the_library_leaves_the_process_environment_alone():
    # a library must not set BLAS or numpy variables in its user's process; the pool's
    # workers still start with them (one BLAS thread each)
    import os

    from vhop_env import PROCESS_DEFAULTS

    env = {k: v for k, v in os.environ.items() if k not in PROCESS_DEFAULTS}
    code = ("import os, validation, estimation, vhop_casadi\n"
            "from validation.executors import default_executor\n"
            "ex = default_executor(1)\n"
            "print(ex.submit(os.getenv, 'OMP_NUM_THREADS').result(),\n"
            "      ex.submit(os.getenv, 'NUMPY_MADVISE_HUGEPAGE').result(),\n"
            "      sorted(v for v in os.environ if v in %r))\n"
            "ex.shutdown()" % (sorted(PROCESS_DEFAULTS),))
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.stdout.split() == ["1", "0", "[]"], out.stderr


@pytest.mark.parametrize("content, message", [
    ("[1, 2]", "an excitation design is a JSON object, got a list"),
    ('{"kind": "multisine", "fs": "fast", "period": 0.33, "n_samples": 10}',
     "field 'fs': 'fast' must be a number > 0"),
    ("fs = 1000", r"not JSON \(line 1, column 1"),
    ('{"kind": "sweep"}', "field 'kind': 'sweep' must be one of"),
])
def test_a_bad_design_file_is_refused_naming_the_file_and_field(tmp_path, capsys, content, message):
    rec = tmp_path / "rec.csv"
    rec.write_text("t,u,y\n0,0,0\n0.001,0,0\n")
    (tmp_path / "u.json").write_text(content)
    with pytest.raises(SystemExit) as ex:
        main(["identify", "--data", str(rec), "--design", str(tmp_path / "u.json"),
              "--out", str(tmp_path / "h.npz")])
    assert ex.value.code == 2
    err = capsys.readouterr().err
    assert f"{tmp_path / 'u.json'}: " in err
    assert __import__("re").search(message, err), err


def test_an_output_in_a_missing_directory_is_refused_before_the_work(tmp_path, capsys):
    out = tmp_path / "no" / "u.csv"
    with pytest.raises(SystemExit) as ex:
        main(["excite", "--period", "0.33", "--fs", "1000", "--out", str(out)])
    assert ex.value.code == 2
    assert f"--out cannot be written: the directory {out.parent} does not exist" in \
        capsys.readouterr().err
    from estimation.atomic import atomic_write
    from estimation.errors import FileError
    with pytest.raises(FileError, match="does not exist"):
        atomic_write(out, lambda fh: fh.write(b""))


@pytest.mark.parametrize("argv, message", [
    (["identify", "--data", "REC", "--design", "DESIGN", "--output-snr", "12.5", "--layout", "paper",
      "--k", "5000", "--out", "H"], "--output-snr, --k do not apply with --data"),
    (["identify", "--data", "REC", "--record-out", "R", "--out", "H"],
     "--record-out does not apply with --data"),
    (["identify", "--floquet-multipliers", "0.5", "--out", "H"], "--floquet-multipliers does not "
     "apply without --data"),
    (["identify", "--excitation", "multisine", "--gap-s", "1", "--out", "H"],
     "--gap-s does not apply to --excitation multisine"),
    (["limit-cycle", "--sweep", "a=60:90:2", "--lyapunov"], "--lyapunov does not apply with --sweep"),
    (["limit-cycle", "--map", "a=60:90:2", "period=0.3:0.33:2", "--lyapunov"],
     "--lyapunov does not apply with --sweep, --map"),
    (["limit-cycle", "--map", "a=60:90:2", "period=0.3:0.33:2", "--curve", "fold", "--at", "a=70",
      "--along", "period=0.3:0.33:2"], "--along does not apply with --map"),
    (["limit-cycle", "--workers", "2"], "--workers does not apply without --map or --basins"),
    (["limit-cycle", "--along", "period=0.3:0.33:2"], "--along does not apply without --curve"),
])
def test_options_that_do_not_apply_are_refused_by_name(tmp_path, capsys, argv, message):
    # "--layout paper" is the default: only the options that change something are named
    rec = tmp_path / "rec.csv"
    rec.write_text("t,u,y\n0,0,0\n0.001,0,0\n")
    files = {"REC": str(rec), "DESIGN": str(tmp_path / "u.json"), "H": str(tmp_path / "h.npz"),
             "R": str(tmp_path / "r.npz")}
    with pytest.raises(SystemExit) as ex:
        main([files.get(a, a) for a in argv])
    assert ex.value.code == 2
    assert message in capsys.readouterr().err
