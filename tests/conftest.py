
# Tiny matrix products in Python loops run far slower with a multithreaded BLAS
# on a shared 2-core machine.
from vhop_env import process_defaults  # noqa: E402

process_defaults()  # before numpy loads

import pytest  # noqa: E402


@pytest.fixture(scope="session")
def vhop():
    from vhop_casadi import vhop_model
    return vhop_model()


@pytest.fixture(scope="session")
def vhop_lc(vhop):
    from vhop_casadi.limit_cycle import find_limit_cycle
    return find_limit_cycle(vhop)


@pytest.fixture(scope="session")
def quick_reproduction(tmp_path_factory):
    """``(out, summary)`` of one quick reproduction (figures on, two worker processes),
    shared by the tests that read it: it is the suite's longest computation."""
    from validation.reproduce import Settings, reproduce
    from validation.executors import default_executor

    out = tmp_path_factory.mktemp("quick") / "rep"
    with default_executor(2) as ex:
        summary = reproduce(out, settings=Settings.quick(), executor=ex, progress=False)
    return out, summary


@pytest.fixture(scope="session")
def reference_apex_m(vhop_lc):
    """The default orbit's apex height (m) by the independent simulator of
    ``reference_vhop`` (scipy's DOP853 at rtol 1e-11), sampled every 1e-5 s over the
    10th period from the orbit's state: the apex's sampling error is g dt^2 / 8 ~ 1e-10 m."""
    import numpy as np

    import reference_vhop as ref

    T = ref.P["T"]
    t = np.arange(0.0, 10 * T, 1e-5)
    tt, h, _ = ref.simulate(vhop_lc.state0, vhop_lc.modes[0], t[-1], lambda s: 0.0, t)
    return float(h[tt > 9 * T].max())


def period_doubling_residual(a: float) -> float:
    """``|mu + 1|`` of the default hopper's multiplier nearest -1 at pumping ``a`` (N), the
    orbit found from the stable one at 185 N: 0 at the period-doubling, and 0.057 per N
    around it (measured at 189.95 and 189.97 N), so 3e-4 is 5e-3 N of location."""
    import numpy as np

    from vhop_casadi import VhopParams, find_limit_cycle, stability, vhop_model

    guess = find_limit_cycle(vhop_model(VhopParams(a=185.0)))
    mu = stability(find_limit_cycle(vhop_model(VhopParams(a=a)), guess=guess)).multipliers
    return float(np.min(np.abs(mu + 1)))
