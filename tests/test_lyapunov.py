"""The largest Lyapunov exponent against independent numbers: a closed form, the monodromy."""
import numpy as np
import pytest

from vhop_casadi import VhopParams, drop_state, find_limit_cycle, stability, vhop_model
from vhop_casadi.lyapunov import lyapunov_exponent


def test_rest_in_stance_decays_at_the_legs_damping():
    # a 0.02 m drop comes to rest in stance (test_coexisting_attractors...): the body on
    # the pinned leg is a damped oscillator M h'' + d h' + k h = forcing, whose exponent
    # is -d / (2 M) = -2.2222 1/s
    p = VhopParams()
    lam = lyapunov_exponent(vhop_model(p), drop_state(p, 0.02), "flight")
    assert lam.n_events == 0
    assert lam.exponent == pytest.approx(-p.d / (2 * p.M), abs=2e-3)  # measured -2.22173


@pytest.mark.parametrize("a, periods", [(90.0, 1), (200.0, 2)])
def test_stable_orbit_exponent_is_its_monodromy_rate(a, periods):
    # measured: -0.4861 against -0.4960 (a = 90), -0.47767 against -0.47799 (a = 200, period 2)
    p = VhopParams(a=a)
    model = vhop_model(p)
    lam = lyapunov_exponent(model, drop_state(p), "flight")
    rho = stability(find_limit_cycle(model, periods=periods)).spectral_radius
    assert lam.exponent == pytest.approx(np.log(rho) / (periods * p.period), abs=0.02)


def test_past_the_cascade_the_motion_is_chaotic():
    # a = 250 N, past the doublings at 189.9, 227.2 and 233.7 N: measured 1.78 1/s over 100
    # periods (1.476 over the command's default, test_readme_states_the_exponent_the_command_gives)
    p = VhopParams(a=250.0)
    lam = lyapunov_exponent(vhop_model(p), drop_state(p), "flight", n_periods=100)
    assert lam.exponent > 1.0
    with pytest.raises(ValueError, match="n_periods=0 must be an integer >= 1"):
        lyapunov_exponent(vhop_model(p), drop_state(p), "flight", n_periods=0)


def test_readme_states_the_exponent_the_command_gives(capsys):
    # README's figure at 250 N is what `vhop limit-cycle --a 250 --lyapunov` prints (it
    # said 1.78 while the command gave 1.476); 3 decimals in README: half a unit of 1e-3
    import re
    from pathlib import Path

    from validation.cli import main

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    stated = float(re.search(r"at 250 N, past the cascade,\s+\+([0-9.]+) 1/s", readme).group(1))
    main(["limit-cycle", "--a", "250", "--lyapunov"])
    printed = float(re.search(r"settles on: ([-0-9.]+) 1/s", capsys.readouterr().out).group(1))
    assert printed == pytest.approx(stated, abs=5e-4)
