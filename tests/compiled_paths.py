"""The compiled variants of a test: skipped where no C compiler builds them, except where
``VHOP_REQUIRE_C=1`` (CI, which has one) makes a missing library a failure."""
import pytest

from clibrary import compiler_required


def require_compiled(lib, what: str):
    """Skip (or, with ``VHOP_REQUIRE_C=1``, fail) the calling test where ``lib`` is None."""
    if lib is None:
        message = f"{what} could not be built here (no working C compiler)"
        if compiler_required():
            pytest.fail(message + "; VHOP_REQUIRE_C=1 requires it")
        pytest.skip(message)
