import numpy as np
import pytest

import ltp_reference as L
from estimation import HTF, Record, chirp_train, estimate_htf
from estimation.record import RecordError

MU = np.exp(-L.A0 * L.T)  # Floquet multiplier of the scalar test system


@pytest.fixture(scope="module")
def ltp_record():
    c = chirp_train(period=L.T, f1_hz=5.0)
    return Record(c.t, c.u, L.simulate(c.t, c.u), L.T)


def _errors(htf, f1=5.0):
    nu = 2 * np.pi * np.linspace(-f1, f1, 1001)
    out = {}
    for k in range(-2, 3):
        ref = L.htf_harmonic_balance(k, nu + k * L.WP)
        out[k] = np.max(np.abs(htf.evaluate(k, nu + k * L.WP) - ref)) / np.max(np.abs(ref))
    return out


def test_recovers_harmonic_balance_htf(ltp_record):
    htf, info = estimate_htf(ltp_record, 5, alpha=1e-6, band_hz=10.0, floquet_multipliers=[MU])
    err = _errors(htf)
    # issue 3: every |k| <= 2 within 2 % of its peak over the excited band
    assert max(err.values()) < 0.02, err
    assert info.n_windows == 1


def test_invariances(ltp_record):
    kw = dict(alpha=1e-6, band_hz=8.0, floquet_multipliers=[MU])
    base, _ = estimate_htf(ltp_record, 5, **kw)
    r = ltp_record
    # a delay of exactly one period: exp(j k wp T) = 1. The design matrices then agree to
    # 2e-15 of their largest entry (t + T rounds); the normal matrix at alpha 1e-6 amplifies
    # that to 1.5e-9 of max |G| where k = -2 is 1e-3 of it (numpy 2.4, scipy 1.17)
    delayed, _ = estimate_htf(Record(r.t + L.T, r.u, r.y, L.T), 5, **kw)
    np.testing.assert_allclose(delayed.G, base.G, rtol=0, atol=1e-8 * np.abs(base.G).max())
    same, _ = estimate_htf(Record(r.t, 3.0 * r.u, 3.0 * r.y, L.T), 5, **kw)
    np.testing.assert_allclose(same.G, base.G, rtol=0, atol=1e-9 * np.abs(base.G).max())
    scaled, _ = estimate_htf(Record(r.t, r.u, 7.0 * r.y, L.T), 5, **kw)
    np.testing.assert_allclose(scaled.G, 7.0 * base.G, rtol=0, atol=1e-8 * np.abs(base.G).max())


def test_banded_and_casadi_solvers_agree():
    c = chirp_train(period=L.T, f1_hz=2.0, duration_s=5.0, n_copies=5, fs=50.0)
    rec = Record(c.t, c.u, L.simulate(c.t, c.u), L.T)
    kw = dict(alpha=1e-6, band_hz=3.0, floquet_multipliers=[MU])
    a, _ = estimate_htf(rec, 3, solver="banded", **kw)
    b, _ = estimate_htf(rec, 3, solver="casadi", **kw)
    np.testing.assert_allclose(a.G, b.G, rtol=0, atol=1e-9 * np.abs(a.G).max())
    # the Linsol plugin and its options are passed through to CasADi
    c, _ = estimate_htf(rec, 3, solver="casadi", solver_options={"plugin": "lapacklu"}, **kw)
    np.testing.assert_allclose(c.G, a.G, rtol=0, atol=1e-9 * np.abs(a.G).max())
    with pytest.raises(RuntimeError, match="no_such_plugin"):
        estimate_htf(rec, 3, solver="casadi", solver_options={"plugin": "no_such_plugin"}, **kw)
    with pytest.raises(RuntimeError, match="no_such_option"):
        estimate_htf(rec, 3, solver="casadi", solver_options={"options": {"no_such_option": 1}}, **kw)
    with pytest.raises(ValueError, match=r"\['plugin'\] are not options of solver='banded'"):
        estimate_htf(rec, 3, solver="banded", solver_options={"plugin": "ma27"}, **kw)
    with pytest.raises(ValueError, match="solver='scipy' must be one of"):
        estimate_htf(rec, 3, solver="scipy", **kw)


def test_a_new_factor_takes_over_the_old_ones_storage():
    # the normal equations with the free response, solved densely, are the reference; a
    # factor whose band went to the next alpha's refuses to solve instead of answering wrong
    from estimation.floquet import floquet_poles
    from estimation.problem import HTFProblem
    from estimation.real_form import real_form_dense

    c = chirp_train(period=L.T, f1_hz=2.0, duration_s=5.0, n_copies=5, fs=50.0)
    prob = HTFProblem([Record(c.t, c.u, L.simulate(c.t, c.u), L.T)], 3, 3.0)
    prob.use_columns(prob.dense_columns(floquet_poles([MU], L.T, 2)))
    b, bc = prob.rhs(prob.Ys)
    first = prob.factor(1e-6)
    for alpha in (1e-4, 1e-6, 1e-4):
        theta, cr = prob.solve(alpha)
        K = prob.normal_matrix(alpha).toarray()
        Kgc = prob.P.T @ real_form_dense((prob.AH @ prob.Ac).toarray())
        full = np.block([[K, Kgc], [Kgc.T, prob.Kcc]])
        x = np.linalg.solve(full, np.concatenate([b, bc]))
        np.testing.assert_allclose(theta, x[:len(b)], rtol=0, atol=1e-8 * np.abs(x).max())
        np.testing.assert_allclose(cr, x[len(b):], rtol=0, atol=1e-8 * np.abs(x).max())
    with pytest.raises(RuntimeError, match="storage went to a newer factor"):
        first(b)
    # the penalty applied by its stencils is the band's penalty part, weighted or not
    rng = np.random.default_rng(5)
    t = rng.standard_normal((len(theta), 3))
    np.testing.assert_allclose(prob.value_power(t), np.sum(np.abs(prob.values(t)) ** 2, axis=1),
                               rtol=1e-12)
    for weight in (None, rng.uniform(0.5, 2.0, prob.node_active.shape)):
        if weight is not None:
            prob.set_penalty_weight(weight)
        D = (prob.normal_matrix(1e-3) - prob.normal_matrix(0.0)).toarray() / 1e-3
        np.testing.assert_allclose(prob.penalty_times(theta), D @ theta, rtol=0,
                                   atol=1e-9 * np.abs(D @ theta).max())


def test_auto_alpha_reports_choice(ltp_record):
    htf, info = estimate_htf(ltp_record, 5, alpha="auto", alphas=[1e-9, 1e-6, 1e-2], band_hz=8.0,
                             floquet_multipliers=[MU], smoothness="uniform")
    assert info.alpha in (1e-9, 1e-6, 1e-2) and len(info.cv_scores) == 3
    # a huge penalty flattens G: its GCV score (misfit) is the worst of the three
    assert info.cv_scores[2] == max(info.cv_scores)
    assert htf.metadata["estimate"]["alpha"] == info.alpha


def test_grid_step_interpolates_between_nodes(ltp_record):
    # Gt = d G is smooth on the peak prior's scale (0.5 Hz): cubic interpolation between
    # nodes 4 bins (0.01 Hz) apart moves the error against the harmonic balance by less
    # than 5e-4 of the peak (measured 3e-4; the issue-3 bound is 2e-2)
    kw = dict(alpha=1e-6, band_hz=10.0, floquet_multipliers=[MU])
    fine, info1 = estimate_htf(ltp_record, 5, **kw)
    coarse, info4 = estimate_htf(ltp_record, 5, grid_step=4, **kw)
    assert info4.grid_step == 4 and info4.n_unknowns < info1.n_unknowns / 3.5
    # the HTF is still reported on the finest grid
    assert coarse.G.shape == fine.G.shape
    e1, e4 = _errors(fine), _errors(coarse)
    assert max(e4.values()) < 0.02, e4
    assert all(abs(e4[k] - e1[k]) < 5e-4 for k in e1), (e1, e4)


def test_wide_band_adds_unknowns_only_below_its_output_band(ltp_record):
    prob_kw = dict(alpha=1e-6, band_hz=3.0, floquet_multipliers=[MU])
    narrow, _ = estimate_htf(ltp_record, 5, **prob_kw)
    wide, _ = estimate_htf(ltp_record, 5, wide_band_hz=6.0, wide_output_hz=4.0, **prob_kw)
    f_out = np.abs(wide.omega) / (2 * np.pi)
    nu = np.abs(wide.omega[None, :] - wide.harmonics[:, None] * wide.omega_p) / (2 * np.pi)
    extra = wide.identified & ~narrow.identified
    assert extra.any() and np.all(nu[extra] <= 6.0) and np.all(f_out[None, :].repeat(5, 0)[extra] <= 4.0)
    assert np.array_equal(wide.identified[nu <= 3.0 - 1e-3], narrow.identified[nu <= 3.0 - 1e-3])


@pytest.mark.parametrize("kw, msg", [
    (dict(n_harmonics=5, grid_step=0), "grid_step=0"),
    (dict(n_harmonics=5, wide_band_hz=2.0), "wide_band_hz=2.0 must be above band_hz=8.0"),
    (dict(n_harmonics=5, wide_output_hz=3.0), "needs wide_band_hz"),
    (dict(n_harmonics=4), "odd integer"), (dict(n_harmonics=5, alpha=-1.0), "alpha=-1.0"),
    (dict(n_harmonics=5, alpha="gcv"), "alpha='gcv'"), (dict(n_harmonics=5, band_hz=-2.0), "band_hz"),
    (dict(n_harmonics=5, floquet_multipliers=[1.2]), "0 < |mu| < 1"),
])
def test_bad_arguments(ltp_record, kw, msg):
    n_h = kw.pop("n_harmonics")
    kw.setdefault("band_hz", 8.0)
    with pytest.raises(ValueError, match=msg.replace("|", r"\|")):
        estimate_htf(ltp_record, n_h, **kw)


def test_sample_rate_too_low_for_harmonics():
    c = chirp_train(period=L.T, f1_hz=2.0, duration_s=5.0, n_copies=3, fs=50.0)
    rec = Record(c.t, c.u, c.u, L.T)
    with pytest.raises(RecordError, match="too low"):
        estimate_htf(rec, 21, alpha=1.0, band_hz=3.0)


def test_floquet_multiplier_estimated_from_the_record(ltp_record):
    # The scalar system's multiplier is exp(-a0 T) = 0.517; the record alone
    # (no model) must reveal it through the free response at its wrap.
    htf, info = estimate_htf(ltp_record, 5, alpha=1e-6, band_hz=10.0, floquet_multipliers="auto")
    (mu_found,) = info.floquet_multipliers
    re, im = mu_found.real, mu_found.imag
    # Nelder-Mead stops at xatol 1e-3 in log|mu| and arg(mu)
    assert abs(complex(re, im) - MU) < 5e-3 * MU
    assert max(_errors(htf).values()) < 0.02


def test_delay_by_a_fraction_of_a_period(ltp_record):
    # Time is absolute: relabelling the samples as starting tau later shifts the
    # cycle phase, and the HTF of the shifted system is G_k exp(-j k wp tau).
    # A whole period (exp(j k wp T) = 1) could not tell this from window time.
    kw = dict(alpha=1e-6, band_hz=8.0, floquet_multipliers=[MU])
    base, _ = estimate_htf(ltp_record, 5, **kw)
    tau = 0.37 * L.T
    r = ltp_record
    shifted, _ = estimate_htf(Record(r.t + tau, r.u, r.y, L.T), 5, **kw)
    phase = np.exp(-1j * base.harmonics[:, None] * L.WP * tau)
    # to rounding amplified as in test_invariances
    np.testing.assert_allclose(shifted.G, base.G * phase, rtol=0, atol=1e-8 * np.abs(base.G).max())


def test_windows_given_as_a_list(ltp_record):
    # Two halves of the record as windows, each with its own free response:
    # still the harmonic-balance HTF to 2 % of its peak (as the whole record).
    half = np.floor(0.5 * ltp_record.duration_s / L.T) * L.T  # whole periods each
    htf, info = estimate_htf(ltp_record, 5, alpha=1e-6, band_hz=10.0, floquet_multipliers=[MU],
                             windows=[(0.0, half), (half, 2 * half)])
    assert info.n_windows == 2
    err = _errors(htf)
    assert max(err.values()) < 0.02, err
    with pytest.raises(ValueError, match="windows"):
        estimate_htf(ltp_record, 5, alpha=1e-6, band_hz=10.0, windows=[(0.0, half), (half, half + 5)])


def test_detect_band_hz_ignores_white_input_noise(ltp_record):
    from estimation.preprocess import detect_band_hz

    # a 0-5 Hz chirp train: the band ends past 5 Hz, within the leakage of the copies' starts
    clean = detect_band_hz(ltp_record)
    assert 5.0 <= clean <= 10.0, clean
    # white noise at SNR 12.5 on u spreads over 0-Nyquist; its floor is taken off
    r = ltp_record
    rng = np.random.default_rng(0)
    noisy_u = r.u + rng.normal(0, np.sqrt(np.mean(r.u ** 2) / 12.5), r.u.shape)
    noisy = detect_band_hz(Record(r.t, noisy_u, r.y, r.period))
    assert 5.0 <= noisy <= 7.0, noisy


def test_input_noise_correction_removes_the_bias(ltp_record):
    # white noise on the measured input only (the system was driven by the clean input),
    # at 0.3 of the input's power: least squares shrinks G towards zero, by about 3 % here
    # (the significance shrinkage, a bias of its own, is off: shrink=False)
    r = ltp_record
    kw = dict(alpha=1e-6, band_hz=8.0, floquet_multipliers=[MU], smoothness="uniform",
              shrink=False)
    clean, _ = estimate_htf(r, 5, **kw)
    sigma2 = np.mean(r.u ** 2) / 0.3
    u = r.u + np.random.default_rng(1).normal(0, np.sqrt(sigma2), r.u.shape)
    noisy = Record(r.t, u, r.y, L.T)
    nu = np.abs(clean.omega) / (2 * np.pi)
    sel = clean.identified[2] & (nu > 0.3) & (nu < 4.5)

    def gain(mode):
        htf, info = estimate_htf(noisy, 5, input_noise=mode, **kw)
        return float(np.median((htf.G[2, sel] / clean.G[2, sel]).real)), info

    biased, info = gain("ignore")
    assert info.indefinite_factors == 0
    with pytest.warns(RuntimeWarning, match="not positive definite.*sparse LU"):
        corrected, info = gain("correct")
    # the correction's K is indefinite where the input is weak: solved by LU, and recorded
    assert info.indefinite_factors >= 1
    # the noise variance from the upper half band, to the median's spread (0.3 % here)
    assert info.input_noise_variance == pytest.approx(sigma2, rel=0.01)
    # measured: 0.971 ignored, 1.001 corrected (the median over 4000 grid points)
    assert biased < 0.98
    assert abs(corrected - 1) < 0.2 * (1 - biased)
    # noise above the input at lines of the band: a clear error, not a failed factorisation
    loud = Record(r.t, r.u + np.random.default_rng(1).normal(0, np.sqrt(10 * np.mean(r.u ** 2)),
                                                               r.u.shape), r.y, L.T)
    with pytest.raises(RecordError, match="outweighs the input at some lines"):
        estimate_htf(loud, 5, input_noise="correct", **kw)


def test_residue_columns_are_the_pole_terms(ltp_record):
    # a residue of 1 on pole p of harmonic k adds 1 / (j w - p) to G_k on its band, nothing
    # to the other harmonics; the poles are lambda + j m wp within 1 Hz of each band
    from estimation.floquet import floquet_poles
    from estimation.problem import HTFProblem
    prob = HTFProblem([ltp_record], 5, 3.0, peak_exponents=floquet_poles([MU], L.T, 4))
    lam = np.log(MU) / L.T
    prob.use_columns(prob.dense_columns(None, [lam]))
    poles = prob.residue_poles([lam])
    i = 3  # k = 1: band 3.03 +- 3 Hz, poles at m wp, m = 0, 1, 2 (0 and 6.06 Hz within 1 Hz)
    assert np.allclose(poles[i], lam + 1j * L.WP * np.arange(0, 3))
    col = sum(len(p) for p in poles[:i]) + 1  # its pole at 1 wp
    cr = np.zeros(2 * prob.n_c)
    cr[2 * (prob.n_free + col)] = 1.0
    G = prob.to_grid(prob.values(np.zeros(prob.P.shape[1]), cr))
    on = prob.active[i]
    assert np.allclose(G[i, on], 1 / (1j * prob.omega[on] - (lam + 1j * L.WP)), rtol=1e-12)
    assert np.all(G[np.arange(5) != i] == 0)
    # the residues' data columns are A applied to those values
    assert np.allclose(prob.fitted(np.zeros(prob.P.shape[1]), cr),
                       prob.A @ prob.values(np.zeros(prob.P.shape[1]), cr))


def test_dense_columns_are_values_and_the_schur_complement_follows_them(ltp_record):
    # mapped residues are a new set; the set they came from is unchanged, and a solve with
    # it after one with the mapped set is the first solve again (the Schur complement is
    # keyed by the set, not left from the last one); each solve equals the dense normal
    # equations' solution of its own columns
    from estimation.floquet import floquet_poles
    from estimation.problem import HTFProblem
    from estimation.real_form import real_form_dense
    prob = HTFProblem([ltp_record], 5, 3.0, peak_exponents=floquet_poles([MU], L.T, 4))
    lam = np.log(MU) / L.T
    free = prob.dense_columns(None, [lam])
    Ac = free.Ac.copy()
    T = np.random.default_rng(0).normal(size=(free.n_res, 3)) + 0j
    mapped = free.mapped(T)
    assert mapped.n_c == 3 and mapped.n_residue_unknowns == 3 and free.n_c == free.n_res
    with pytest.raises(ValueError, match="on mapped ones"):
        mapped.mapped(np.eye(free.n_res, 2))
    alpha = 1e-3
    K = prob.normal_matrix(alpha)
    b = prob.rhs(prob.Ys)[0]

    def dense(cols):  # the bordered normal equations, by a sparse direct solve
        import scipy.sparse as sp
        import scipy.sparse.linalg as spl
        Kgc = prob.P.T @ real_form_dense(prob.AH @ cols.Ac)
        bc = real_form_dense(cols.Ac.conj().T @ prob.Ys[:, None])[:, 0]
        full = sp.bmat([[K, sp.csr_matrix(Kgc)], [sp.csr_matrix(Kgc.T), sp.csr_matrix(cols.Kcc)]])
        return spl.spsolve(full.tocsc(), np.concatenate([b, bc]))[:len(b)]

    prob.use_columns(free)
    first = prob.solve(alpha)[0].copy()
    prob.use_columns(mapped)
    second = prob.solve(alpha)[0]
    prob.use_columns(free)
    again = prob.solve(alpha)[0]
    assert np.array_equal(free.Ac, Ac)
    assert np.array_equal(again, first)
    # the ridges (1e-10 of the data's diagonal, 1e-12 of the Schur complement's) on nearly
    # collinear residue columns move the solve by ~1e-7 of its size; the two sets' solves
    # differ by more than 1e-2 of it
    for got, cols in ((first, free), (second, mapped)):
        assert np.max(np.abs(got - dense(cols))) < 1e-6 * np.max(np.abs(got))
    assert np.max(np.abs(second - first)) > 1e-2 * np.max(np.abs(first))


def test_residues_on_the_refined_pole_halve_the_noise_error(ltp_record):
    # SPEC 11: every G_k shares the Floquet poles. The scalar system is nothing but its
    # poles, so free residues on them leave the penalty a smooth rest. At SNR 12.5 (output)
    # the free response alone puts the multiplier 0.46 off and the rms error of G_k,
    # |k| <= 2, against harmonic balance is 0.20; the refined multiplier is 0.002 off and
    # the error with the residues 0.10
    rng = np.random.default_rng(0)
    y = ltp_record.y + rng.normal(0, np.sqrt(np.mean(ltp_record.y ** 2) / 12.5), len(ltp_record.y))
    rec = Record(ltp_record.t, ltp_record.u, y, L.T)
    nu = 2 * np.pi * np.linspace(-5.0, 5.0, 501)
    ref = {k: L.htf_harmonic_balance(k, nu + k * L.WP) for k in range(-2, 3)}

    def rms_error(htf):
        return np.sqrt(np.mean([np.mean(np.abs(htf.evaluate(k, nu + k * L.WP) - r) ** 2)
                                / np.mean(np.abs(r) ** 2) for k, r in ref.items()]))

    kw = dict(band_hz=10.0, floquet_multipliers="auto", shrink=False)
    plain, _ = estimate_htf(rec, 5, residues=False, **kw)
    htf, info = estimate_htf(rec, 5, residue_form="free", **kw)
    assert info.n_residues > 0 and info.n_residue_unknowns == info.n_residues
    (mu_found,) = info.floquet_multipliers
    re, im = mu_found.real, mu_found.imag
    assert abs(complex(re, im) - MU) < 0.01
    assert rms_error(htf) < 0.6 * rms_error(plain), (rms_error(htf), rms_error(plain))
    # the residues as the one Floquet mode makes them, c_m b_(k-m) (the default): 0.082
    # against 0.104 free; the multiplier's estimate is 0.001 off the real axis, so its pole
    # and mirror image are one pole, fitted as their sum
    factored, finfo = estimate_htf(rec, 5, **kw)
    assert finfo.n_residue_unknowns < 0.5 * finfo.n_residues
    assert rms_error(factored) < 0.9 * rms_error(htf), (rms_error(factored), rms_error(htf))
    # and the values that stand below their noise, shrunk towards 0, cost less than they
    # bring: the error of sum_k G_k (what a prediction sees) of the free residues' estimate
    # falls by 10 %
    from estimation.harmonics import significance_weights

    def total_error(G):
        h = HTF(htf.harmonics, htf.omega, G, htf.period, htf.identified)
        return np.sqrt(sum(np.mean(np.abs(h.evaluate(k, nu + k * L.WP) - r) ** 2) for k, r in ref.items())
                       / sum(np.mean(np.abs(r) ** 2) for r in ref.values()))

    df = (htf.omega[1] - htf.omega[0]) / (2 * np.pi)
    shrunk = htf.G * significance_weights(htf.G, htf.G_std_noise, htf.identified, df)
    assert total_error(shrunk) < 0.95 * total_error(htf.G), (total_error(shrunk), total_error(htf.G))


def test_significance_weights_are_the_positive_part_james_stein_factor():
    from estimation.harmonics import significance_weights
    G = np.full((2, 50), 2.0 + 0j)
    std = np.array([np.full(50, 1.0), np.full(50, 3.0)])
    identified = np.ones((2, 50), bool)
    identified[0, 40:] = False
    f = significance_weights(G, std, identified, df_hz=0.01, width_hz=0.05)
    assert np.allclose(f[0, :40], 1 - 1 / 4) and np.all(f[0, 40:] == 0)
    assert np.all(f[1] == 0)  # |G| below its std: noise alone explains it


def test_the_default_estimate_is_the_shrunk_one(ltp_record):
    from estimation.harmonics import significance_weights
    rng = np.random.default_rng(1)
    y = ltp_record.y + rng.normal(0, np.sqrt(np.mean(ltp_record.y ** 2) / 12.5), len(ltp_record.y))
    rec = Record(ltp_record.t, ltp_record.u, y, L.T)
    kw = dict(alpha=1e-4, band_hz=8.0, floquet_multipliers=[MU])
    raw, _ = estimate_htf(rec, 5, shrink=False, **kw)
    default, info = estimate_htf(rec, 5, **kw)
    assert "white noise measured above the band" in info.separation
    df = (raw.omega[1] - raw.omega[0]) / (2 * np.pi)
    w = significance_weights(raw.G, raw.G_std_noise, raw.identified, df)
    assert np.all((w >= 0) & (w < 1)) and np.median(w[raw.identified]) > 0.5
    np.testing.assert_allclose(default.G, raw.G * w, rtol=0, atol=1e-12 * np.abs(raw.G).max())
    np.testing.assert_array_equal(default.G_std, raw.G_std)


def test_an_indefinite_schur_complement_gets_the_minimum_norm_solution():
    # collinear dense columns: S = B B^T of rank 4 in 6, with rounding-sized negative
    # curvature along its null space (what Kcc - W^T W leaves); the solve must be the
    # minimum-norm least-squares solution of the positive part, not a failure
    from estimation.factorisation import schur_factor
    rng = np.random.default_rng(3)
    B = rng.standard_normal((6, 4))
    S0 = B @ B.T
    null = np.linalg.svd(B.T)[2][-1]
    S = S0 - 1e-8 * np.trace(S0) / 6 * np.outer(null, null)
    b = S0 @ rng.standard_normal(6)
    x = schur_factor(S)(b)
    ref = np.linalg.lstsq(S0, b, rcond=None)[0]
    assert np.allclose(x, ref, rtol=0, atol=1e-9 * np.abs(ref).max())
    # a positive definite S is solved as before (Cholesky)
    S1 = S0 + np.eye(6)
    assert np.allclose(schur_factor(S1)(b), np.linalg.solve(S1, b), rtol=1e-10)
    # rounding far beyond the usual (-5e-4 of the trace: a relative penalty 1e8 times the
    # data's) on normal equations semi-definite by construction: still the minimum-norm
    # solution; where they may be indefinite (an input-noise correction) it is refused
    S2 = S0 - 5e-4 * np.trace(S0) / 6 * np.outer(null, null)
    assert np.allclose(schur_factor(S2)(b), ref, rtol=0, atol=1e-9 * np.abs(ref).max())
    with pytest.raises(np.linalg.LinAlgError, match="Schur complement has an eigenvalue"):
        schur_factor(S2, semidefinite=False)


def test_gcv_passes_over_an_alpha_that_cannot_be_solved(ltp_record, monkeypatch):
    # an alpha whose solve fails is no candidate (scored inf, the search goes on); where
    # every candidate fails, the first failure is raised
    import estimation.regularisation as R
    from estimation.problem import HTFProblem
    prob = HTFProblem([ltp_record], 5, 3.0)
    solve = R.gcv_score

    def failing_above(limit):
        def gcv(prob, alpha, probes):
            if alpha > limit:
                raise np.linalg.LinAlgError(f"no solution at {alpha:g}")
            return solve(prob, alpha, probes)
        return gcv

    monkeypatch.setattr(R, "gcv_score", failing_above(1e-4))
    best, alphas, scores = R.choose_alpha(prob, [1e-6, 1e-5, 1e-3, 1e-2])
    assert best in (1e-6, 1e-5) and scores[2:] == [np.inf, np.inf]
    monkeypatch.setattr(R, "gcv_score", failing_above(0.0))
    with pytest.raises(np.linalg.LinAlgError, match="no solution at 1e-06"):
        R.choose_alpha(prob, [1e-6, 1e-5])


def test_the_walk_finds_a_minimum_by_its_parabola():
    # a score whose log is a parabola in log alpha: the walk brackets it and its one
    # parabola lands on the minimum exactly, in 5 scores (the old grid's 2-decade walk and
    # its two 1-decade neighbours took 6 and stopped a decade away)
    from estimation.regularisation import walk_and_refine
    calls = []

    def f(x):
        calls.append(x)
        return float(np.exp(0.7 * (x - (-6.3)) ** 2))

    best = walk_and_refine(f, -5.0, 2.0, bounds=(-9, -1))
    assert abs(best - (-6.3)) < 1e-9 and len(calls) == 5
    # flat at the minimum (under noise): the vertex within a quarter step of the best is
    # not scored, and a best point at an end of the bounds gets its half steps instead
    def h(x):
        calls.append(x)
        return float(np.exp(0.7 * (x - (-6.1)) ** 2))

    calls.clear()
    assert walk_and_refine(h, -6.0, 1.0) == -6.0 and calls == [-5.0, -6.0, -7.0]

    def g(x):  # downhill all the way to the end
        calls.append(x)
        return float(np.exp(-x))

    calls.clear()
    assert walk_and_refine(g, -5.0, 2.0, bounds=(-9, -1)) == 0.0
    assert calls == [-3.0, -5.0, -1.0, -2.0, 0.0]
    # unbounded, still going down when its steps run out (a noise-free record's GCV as
    # alpha falls): the neighbour beyond stands, and no parabola is drawn through a triple
    # whose middle is not its least (its vertex then lies anywhere: 1e-35 was seen)
    calls.clear()
    assert walk_and_refine(g, -5.0, 1.0) == -1.0
    assert calls == [-4.0, -5.0, -3.0, -2.0, -1.0]


def test_gcv_search_reaches_the_minimum_of_a_fine_scan(ltp_record):
    # the walk's alpha scores within 1 % of the least score of a scan every quarter decade
    # over 1e-9..1e-1 (33 factors), with 5-7 factors
    import estimation.regularisation as R
    from estimation.problem import HTFProblem
    prob = HTFProblem([ltp_record], 5, 3.0)
    best, tried, scores = R.choose_alpha(prob, None)
    probes = R.noise_probes(prob, 4, 0)
    scan = [R.gcv_score(prob, 10.0 ** e, probes)[0] for e in np.arange(-9, -0.99, 0.25)]
    assert min(scores) <= 1.01 * min(scan) and len(tried) <= 7
    with pytest.raises(ValueError, match="start=-1.0 must be a finite alpha > 0"):
        R.choose_alpha(prob, None, start=-1.0)


def test_a_problem_that_kept_only_its_factor_solves_that_alpha_alone(ltp_record):
    # the estimate lets the data's band go once alpha is chosen (a 30-minute record's peak
    # then fits in 2 GiB): solves with that alpha are unchanged, any other is refused
    from estimation.problem import HTFProblem
    prob = HTFProblem([ltp_record], 3, 3.0)
    before = prob.solve(1e-6)[0]
    prob.keep_only_factor(1e-6)
    assert np.array_equal(prob.solve(1e-6)[0], before)
    with pytest.raises(RuntimeError, match="kept only the factor of alpha=1e-06"):
        prob.solve(1e-5)
    with pytest.raises(RuntimeError, match="a new penalty needs a new problem"):
        prob.set_penalty_weight(None)


def test_grid_step_message_offers_only_what_its_caller_takes():
    # HTFProblem takes integer steps only; 'auto' is estimate_htf's (it used to be offered
    # by the shared check, which HTFProblem then refused)
    from estimation.problem import check_grid_step

    with pytest.raises(ValueError, match=r"grid_step='auto' must be an integer >= 1 \(bins between "
                                         r"nodes; estimate_htf also takes 'auto'\)"):
        check_grid_step("auto")


def test_one_options_object_checked_where_it_is_made(ltp_record):
    import dataclasses

    from estimation import EstimatorOptions
    from validation.experiments import IdentConfig

    opts = EstimatorOptions(alpha=1e-6, band_hz=8.0, floquet_multipliers=[MU])
    assert opts.floquet_multipliers == (complex(MU),)  # typed: complex, in a tuple
    by_object, info_a = estimate_htf(ltp_record, 5, opts)
    by_keywords, info_b = estimate_htf(ltp_record, 5, alpha=1e-6, band_hz=8.0,
                                       floquet_multipliers=[MU])
    np.testing.assert_array_equal(by_object.G, by_keywords.G)  # one estimate, bit for bit
    assert info_a.floquet_multipliers == [complex(MU)]
    assert info_a.to_dict()["floquet_multipliers"] == [[MU, 0.0]]
    with pytest.raises(dataclasses.FrozenInstanceError):
        opts.alpha = 1.0
    with pytest.raises(TypeError):
        EstimatorOptions(1e-6)  # keyword-only
    # each bad value is named where the options are made, by every door
    for bad, message in ((dict(residue_form="rank-one"), "residue_form='rank-one' must be one of"),
                         (dict(n_probes=2), "n_probes=2 must be an integer >= 4"),
                         (dict(floquet_multipliers=[1.2]), r"must be non-empty with 0 < \|mu\| < 1"),
                         (dict(grid_step=0), "grid_step=0 must be an integer >= 1"),
                         (dict(alphas=[]), "alphas=.* must be a non-empty list")):
        with pytest.raises(ValueError, match=message):
            EstimatorOptions(**bad)
        with pytest.raises(ValueError, match=message):
            estimate_htf(ltp_record, 5, **bad)
    with pytest.raises(ValueError, match="smoothness='smooth' must be one of"):
        IdentConfig(smoothness="smooth")
    # IdentConfig.robust is the estimator's own defaults, not a second copy of them
    robust = IdentConfig().robust().estimator_options()
    assert (robust.alpha, robust.smoothness, robust.peak_prior) == (
        EstimatorOptions().alpha, EstimatorOptions().smoothness, EstimatorOptions().peak_prior)
