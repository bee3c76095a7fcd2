"""The periodic multisine experiment on the VHOP, end to end."""
from validation.experiments import IdentConfig, identify, sinusoid_test


def test_noise_free_multisine_reaches_the_truncation_floor():
    # Issue 8: 440 s, 0.0707 N rms, n_h = 21: E_rms at 1 Hz <= 0.3 % and at
    # 0.2 Hz <= 0.1 %, the model floor of n_h = 21 (0.24 %, 0.003 %); measured
    # 0.246 % and 0.025 %.
    cfg = IdentConfig(excitation="multisine", f1_hz=4.5, alpha=1e-9)
    htf, info, rec = identify(cfg)
    assert rec.duration_s <= 440.0 and info.n_windows == 1
    assert sinusoid_test(htf, 1.0).e_rms_percent < 0.3
    assert sinusoid_test(htf, 0.2).e_rms_percent < 0.1


def test_wide_multisine_predicts_the_step():
    # Issue 18: the 80 Hz design (70 % of the lines below 5 Hz, the rest log-spaced), n_h 81,
    # every harmonic to 5.1 Hz and the wide band onto outputs below 40 Hz: the paper's step
    # within 2 % and the 1 Hz and 0.2 Hz sinusoids within 0.05 % (the 4.5 Hz design
    # predicts the step to 11 %; the model-based HTF to 0.6 % with the same unknowns), with
    # alpha by GCV (0.2 Hz 0.29 % when the lines reached only outside the band were fitted)
    from validation.experiments import step_test

    cfg = IdentConfig(excitation="multisine", f1_hz=80.0, n_harmonics=81, alpha="auto",
                      smoothness="relative", peak_prior=True)
    htf, info, rec = identify(cfg)
    assert info.grid_step == 8 and info.band_hz == 5.1
    assert step_test(htf).e_rms_percent < 2.0
    assert sinusoid_test(htf, 1.0).e_rms_percent < 0.05
    assert sinusoid_test(htf, 0.2).e_rms_percent < 0.05
