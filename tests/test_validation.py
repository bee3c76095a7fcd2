import dataclasses
import json
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

from estimation.signals import step
from estimation import e_rms
from validation.experiments import steady_window_periods
from validation.sweeps import merge_same_identifications, rows_of, sinusoid_sweep
from validation.theory_htf import TheoryHTF
from validation.vhop_data import vhop_response
from vhop_casadi.linearize import orbit_linearization


def test_e_rms_definition():
    y = np.sin(np.linspace(0, 20, 1000))
    assert e_rms(y, 0.9 * y) == pytest.approx(10.0)
    assert e_rms(y, y) == 0.0
    with pytest.raises(ValueError, match="rms\\(y\\) is zero"):
        e_rms(np.zeros(3), np.zeros(3))


def test_window_is_whole_periods_of_both():
    n = steady_window_periods(1.0, 0.33)
    assert n * 0.33 == pytest.approx(round(n * 0.33))  # 100 periods = 33 input cycles


def test_step_shifts_the_orbit_by_uc_over_k(vhop_lc):
    # a constant uc moves every force and guard by the same
    # amount as lowering the body by uc / k, so the steady state is h_lc + uc / k.
    fs = 1000.0
    t = np.arange(int(40 * fs)) / fs
    y, _ = vhop_response(step(t, 0.0, 0.01), fs=fs)
    # after 121 periods the slow mode (0.848 per period) is down to 2e-9 of
    # the start-up transient, which is ~10x the shift itself
    np.testing.assert_allclose(y[-3300:], 0.01 / 6500.0, rtol=1e-7)
    # so G_0(0) = 1/k and the other harmonics vanish at 0; the model-based HTF
    # gets there at second order in its time step (Filon rule, linear between nodes)
    errs = []
    for step_s in (1e-4, 5e-5):
        H = TheoryHTF(orbit_linearization(vhop_lc, step_s)).harmonics(np.array([0.0]), 5)[0]
        errs.append(abs(H[2] * 6500.0 - 1))
        np.testing.assert_allclose(H[[0, 1, 3, 4]], 0.0, atol=1e-5 / 6500.0)
    assert errs[0] < 1e-5
    assert errs[0] / errs[1] == pytest.approx(4.0, rel=0.2)


@pytest.fixture(scope="module")
def small_htf(tmp_path_factory, vhop_lc):
    from validation.theory_htf import theory_htf
    path = tmp_path_factory.mktemp("h") / "theory.npz"
    theory_htf(vhop_lc, 11, band_hz=3.0, df_hz=0.02).save(path)
    return path


def test_design_map_refuses_bad_grids():
    from vhop_casadi import VhopParams
    from validation.sweeps import design_map

    for args, message in ((("zz", [1, 2], "a", [1, 2]), "map parameter 'zz' must be one of"),
                          (("a", [1, 2], "a", [1, 2]), "must differ, got 'a' twice"),
                          (("a", [70], "period", [0.3, 0.33]), "needs >= 2 values of each")):
        with pytest.raises(ValueError, match=message):
            design_map(VhopParams(), *args)


def test_sweep_same_on_process_pool_and_serially(small_htf):
    freqs = [0.5, 1.5]
    serial = sinusoid_sweep({"t": small_htf}, freqs)
    with ProcessPoolExecutor(max_workers=2) as ex:
        pooled = sinusoid_sweep({"t": small_htf}, freqs, executor=ex)
    assert serial == pooled
    assert all(r["e_rms_percent"] < 5 for r in serial)


def test_sweep_same_on_local_dask_cluster(small_htf):
    # the test extra installs dask: a missing one is a broken install, not a skip
    import dask.distributed as distributed

    freqs = [0.5, 1.5]
    with ProcessPoolExecutor(max_workers=2) as ex:
        pooled = sinusoid_sweep({"t": small_htf}, freqs, executor=ex)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        dasked = sinusoid_sweep({"t": small_htf}, freqs, executor=client.get_executor())
    assert dasked == pooled


@pytest.mark.xdist_group("quick_reproduction")
def test_reproduce_quick_writes_summary_and_resumes(quick_reproduction):
    from validation.reproduce import Settings, reproduce

    out, s1 = quick_reproduction
    summary = json.loads((out / "summary.json").read_text())
    for key in ("sinusoid_sweep", "sinusoid_1hz", "step", "layouts", "noise", "settings", "theory"):
        assert key in summary
    assert {r["layout"] for r in summary["layouts"]} == {"paper", "jump-free"}
    for png in ("fig5_orbit", "fig7_training_fit", "fig8_sinusoid_sweep", "fig9_sinusoid_and_step",
                "fig11_noise", "fig11b_uncertainty", "layouts", "theory_comparison"):
        assert (out / f"{png}.png").stat().st_size > 5000
    assert "| E_rms, 1 Hz sinusoid" in (out / "summary.md").read_text()
    # The numbers (quick settings: 6 s chirps, n_h 11 and 21, one noise seed),
    # measured 7.2 % (paper layout), 2.8 % (jump-free), 0.75 % (gaps), 1.27 %
    # (model-based, n_h 11) at 1 Hz. What must hold whatever the machine: the
    # short paper-layout chirps do worse than the paper's 3.3 % at 20 s but stay
    # within 10 %; each fix of the chirp layout helps (no jumps, then gaps); the
    # segment-wise (naive) estimate is worse than the whole-record one; noise
    # costs accuracy; the multisine beats the chirps at equal duration and rms.
    one_hz = {r["name"]: r["e_rms_1hz_percent"] for r in summary["layouts"]}
    assert 3.3 < summary["sinusoid_1hz"]["e_rms_percent"] < 10
    assert one_hz["jump-free-gaps"] < one_hz["jump-free"] < one_hz["paper"]
    assert one_hz["jump-free-gaps"] < 1.5
    assert one_hz["paper-naive"] > 2 * one_hz["paper"]
    assert summary["theory"]["e_rms_1hz_percent"] < 2.0
    assert summary["noise_medians"]["none"] < summary["noise_medians"]["both"]
    ms = summary["multisine"]
    assert ms["multisine"]["median_e_rms_percent"] < ms["chirp"]["median_e_rms_percent"]
    # 2-sigma bands of the noisy estimates cover the model-based HTF (the coverage test's band)
    assert 0.80 <= summary["uncertainty"]["both"]["coverage_2sigma_median"] <= 0.995
    # an interrupted run: one case lost, one cut off mid-write; resume (here, with
    # no executor) recomputes those two and nothing else, to the same numbers
    (out / "cases" / "tests_theory.json").unlink()
    cut = out / "cases" / "ident_paper_f5_nh11.json"
    before = json.loads(cut.read_text())
    cut.write_text(cut.read_text()[:100])
    mtime = (out / "cases" / "sinusoid_sweep.json").stat().st_mtime_ns
    s2 = reproduce(out, settings=Settings.quick(), progress=False, resume=True, figures=False)
    assert (out / "cases" / "sinusoid_sweep.json").stat().st_mtime_ns == mtime
    after = json.loads(cut.read_text())
    assert after["training_e_rms_percent"] == pytest.approx(before["training_e_rms_percent"], rel=1e-9)
    for key in ("noise", "sinusoid_1hz", "step", "multisine", "layouts"):
        assert s2[key] == s1[key], key
    assert s2["theory"]["e_rms_1hz_percent"] == s1["theory"]["e_rms_1hz_percent"]
    # a resume with other settings is refused, naming what differs
    with pytest.raises(ValueError, match="noise_seeds"):
        reproduce(out, settings=dataclasses.replace(Settings.quick(), noise_seeds=(0, 1)),
                  progress=False, resume=True, figures=False)


def _double(x):
    return 2 * x


def _fail_on_two(x):
    if x == 2:
        raise ValueError("no solution for 2")
    return 2 * x


def test_case_store_keeps_finished_cases_when_one_fails(tmp_path):
    from validation.reproduce import CaseStore

    tasks = {f"c{i}": (_fail_on_two, (i,)) for i in (1, 2, 3)}
    store = CaseStore(tmp_path, False, lambda msg: None, {"s": 1})
    with ProcessPoolExecutor(max_workers=2) as ex, pytest.raises(RuntimeError, match="c2.*no solution"):
        store.run_cases(tasks, ex)
    assert sorted(p.stem for p in (tmp_path / "cases").glob("*.json")) == ["c1", "c3"]
    # a resume reruns only the failed case
    again = CaseStore(tmp_path, True, lambda msg: None, {"s": 1})
    ran = []
    values = again.run_cases({k: (_double, a) for k, (_, a) in tasks.items()},
                             progress=lambda i, n: ran.append(n))
    assert values == {"c1": 2, "c2": 4, "c3": 6} and ran == [1]


def test_same_identifications_run_once():
    # the reproduction's noise group and multisine group share their chirp identifications
    a = {"case": "output", "config": {"seed": 0, "output_snr": 12.5}, "freqs_hz": [0.1, 0.5]}
    b = {"case": "chirp, SNR 12.5", "config": {"output_snr": 12.5, "seed": 0}, "freqs_hz": [0.5, 2.0]}
    c = {"case": "output", "config": {"seed": 1, "output_snr": 12.5}, "freqs_hz": [0.1]}
    unique, source = merge_same_identifications({"a": a, "b": b, "c": c})
    assert list(unique) == ["a", "c"] and source == {"a": "a", "b": "a", "c": "c"}
    assert unique["a"]["freqs_hz"] == [0.1, 0.5, 2.0] and a["freqs_hz"] == [0.1, 0.5]
    rows = [{"case": "output", "f_hz": f, "e_rms_percent": e} for f, e in ((0.1, 1.0), (0.5, 2.0), (2.0, 3.0))]
    assert rows_of(b, rows) == [{"case": "chirp, SNR 12.5", "f_hz": 0.5, "e_rms_percent": 2.0},
                                {"case": "chirp, SNR 12.5", "f_hz": 2.0, "e_rms_percent": 3.0}]
    with pytest.raises(ValueError, match=r"no E_rms at \[2.0\] Hz"):
        rows_of(b, rows[:2])


def test_identify_with_auto_harmonics_and_the_models_multipliers():
    # n_harmonics "auto" with the monodromy's multipliers (an array) used to crash comparing
    # the array with "auto"; the model it picks predicts as well as the fixed n_h 21 one
    # (0.5 / 1 / 2 Hz: 4.38 / 1.95 / 0.77 % against 4.33 / 1.93 / 0.85 %)
    from validation import IdentConfig, identify, sinusoid_test

    base = IdentConfig(layout="jump-free", duration_s=10.0, n_copies=11)
    auto, info, _ = identify(dataclasses.replace(base, n_harmonics="auto"))
    fixed, _, _ = identify(base)
    assert info.n_harmonics_auto["n_harmonics"] == auto.n_harmonics >= 11
    for f in (0.5, 1.0, 2.0):
        assert sinusoid_test(auto, f).e_rms_percent < 1.1 * sinusoid_test(fixed, f).e_rms_percent
