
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
