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
