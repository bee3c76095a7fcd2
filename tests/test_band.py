"""Banded normal matrices and their solves against dense references."""
import numpy as np
import pytest
import scipy.linalg
import scipy.sparse as sp

from compiled_paths import require_compiled
from estimation import band_kernels, solvers
from estimation.band import add_sparse, band_to_sparse, complex_gram_band, folded_real_band


def _banded_complex(rng, n_rows, n, width):
    """A complex sparse matrix whose rows hold ``width`` consecutive columns, rows in
    random order (as several windows' rows are)."""
    starts = rng.integers(0, n - width + 1, n_rows)
    rows = np.repeat(np.arange(n_rows), width)
    cols = (starts[:, None] + np.arange(width)).ravel()
    vals = rng.standard_normal(len(rows)) + 1j * rng.standard_normal(len(rows))
    return sp.csr_matrix((vals, (rows, cols)), shape=(n_rows, n))


def _dense(B, complex_=False):
    u, n = B.shape[0] - 1, B.shape[1]
    M = np.zeros((n, n), complex if complex_ else float)
    for d in range(u + 1):
        j = np.arange(d, n)
        M[j - d, j] = B[u - d, j]
    upper = np.triu(M, 1)
    return np.triu(M) + (upper.conj().T if complex_ else upper.T)


def _real_form(M):
    out = np.empty((2 * M.shape[0], 2 * M.shape[1]))
    out[0::2, 0::2], out[0::2, 1::2] = M.real, -M.imag
    out[1::2, 0::2], out[1::2, 1::2] = M.imag, M.real
    return out


@pytest.mark.parametrize("path", ["compiled", "numpy"])
def test_gram_band_is_a_h_a(monkeypatch, path):
    # scipy's sparse product is the reference; rows in random order, as several windows'
    # rows are
    if path == "numpy":
        monkeypatch.setattr(band_kernels, "band_library", lambda: None)
    else:
        require_compiled(band_kernels.band_library(), "band_solve.c")
    rng = np.random.default_rng(0)
    for width in (1, 3, 7):
        A = _banded_complex(rng, 200, 60, width)
        B = complex_gram_band(A)
        np.testing.assert_allclose(_dense(B, True), (A.conj().T @ A).toarray(), atol=1e-12)


@pytest.mark.parametrize("path", ["compiled", "numpy"])
def test_folded_band_is_p_t_real_form_p(monkeypatch, path):
    if path == "numpy":
        monkeypatch.setattr(band_kernels, "band_library", lambda: None)
    # P as the estimator's symmetry map makes it: among the first n0 = 4 real unknowns
    # one is dropped (Im G_0(0)) and one pair is the mirror of another (with sign)
    rng = np.random.default_rng(1)
    n = 30
    A = _banded_complex(rng, 120, n, 4)
    Bc = complex_gram_band(A)
    add_sparse(Bc, sp.csr_matrix(np.diag(np.full(n, 0.5 + 0j))))
    K = _real_form(_dense(Bc, True))
    n_z = 2 * n
    free = np.ones(n_z, bool)
    free[[1, 2, 3]] = False  # Im of unknown 0 dropped; unknown 1 mirrors unknown 2
    theta_of = -np.ones(n_z, int)
    theta_of[free] = np.arange(free.sum())
    P = np.zeros((n_z, free.sum()))
    P[np.flatnonzero(free), theta_of[free]] = 1.0
    P[2, theta_of[4]], P[3, theta_of[5]] = 1.0, -1.0
    for u_min in (0, 12, 13):
        F = folded_real_band(Bc, sp.csr_matrix(P), 4, u_min)
        assert F.shape[0] - 1 >= u_min
        np.testing.assert_allclose(_dense(F), P.T @ K @ P, atol=1e-12)
        np.testing.assert_allclose(band_to_sparse(F).toarray(), P.T @ K @ P, atol=1e-12)


@pytest.mark.parametrize("path", ["compiled", "lapack"])
def test_panel_solve_equals_lapack_pbtrs(monkeypatch, path):
    # LAPACK's pbtrs (scipy's cho_solve_banded) and a dense triangular solve are the
    # references; PANEL and PANEL_BYTES small give many panels, some shorter than the band
    rng = np.random.default_rng(2)
    monkeypatch.setattr(solvers, "PANEL", 8)
    monkeypatch.setattr(solvers, "PANEL_BYTES", 8 * 8 * 4)
    if path == "lapack":
        monkeypatch.setattr(solvers, "compiled_band_solve", lambda: None)
    else:
        require_compiled(solvers.compiled_band_solve(), "band_solve.c")
    for n, u in ((100, 3), (1001, 20), (83, 20), (5, 0)):
        ab = np.asfortranarray(rng.standard_normal((u + 1, n)) * 0.1)
        ab[u] = u + 2.0
        cb = np.asfortranarray(scipy.linalg.cholesky_banded(ab))
        U = np.triu(_dense(cb))
        # the compiled solve goes 8 columns at a time, then 4, 2 and 1 for the rest
        for b in (rng.standard_normal(n), rng.standard_normal((n, 3)),
                  rng.standard_normal((n, 7)), rng.standard_normal((n, 8)),
                  rng.standard_normal((n, 13))):
            ref = scipy.linalg.cho_solve_banded((cb, False), b)
            tol = 1e-13 * np.abs(ref).max()
            np.testing.assert_allclose(solvers.cholesky_banded_solve(cb, b), ref, rtol=0, atol=tol)
            y = scipy.linalg.solve_triangular(U, b, trans="T")
            np.testing.assert_allclose(solvers.cholesky_banded_solve(cb, b, solvers.FORWARD), y,
                                       rtol=0, atol=1e-13 * np.abs(y).max())
            np.testing.assert_allclose(solvers.cholesky_banded_solve(cb, y, solvers.BACKWARD),
                                       ref, rtol=0, atol=tol)
            # in the right-hand sides' own memory where the layout allows (a C-ordered
            # block of columns; one column goes to LAPACK's pbtrs)
            work = np.array(b)
            x = solvers.cholesky_banded_solve(cb, work, overwrite=True)
            np.testing.assert_allclose(x, ref, rtol=0, atol=tol)
            assert (np.shares_memory(x, work) == (path == "compiled" and np.ndim(b) == 2
                                                  and u > 0))


@pytest.mark.parametrize("path", ["compiled", "numpy"])
def test_scatter_add_equals_fancy_indexing(monkeypatch, path):
    rng = np.random.default_rng(3)
    if path == "numpy":
        monkeypatch.setattr(band_kernels, "band_library", lambda: None)
    B = np.asfortranarray(rng.standard_normal((7, 50)))
    at = rng.choice(B.size, 120, replace=False)
    v = rng.standard_normal(120)
    ref = B.copy(order="F")
    ref.reshape(-1, order="F")[at] += 0.3 * v
    np.testing.assert_array_equal(band_kernels.scatter_add(B, at, v, 0.3), ref)
    with pytest.raises(ValueError, match="outside a band of 350 entries"):
        band_kernels.scatter_add(B, np.array([350]), np.ones(1), 1.0)


def test_compiled_cholesky_equals_lapack_and_refuses_an_indefinite_band():
    # LAPACK's pbtrf is the reference, on bands of every width the compiled factor takes
    # (four rows a block: lengths that leave 0-3 rows over, a band wider than the matrix);
    # a well-conditioned K (diagonally dominant), so rounding alone separates the two
    require_compiled(band_kernels.band_library(), "band_solve.c")
    rng = np.random.default_rng(5)
    for n, u in ((1, 0), (9, 0), (10, 1), (11, 3), (50, 7), (403, 40), (30, 40), (1001, 128)):
        ab = np.asfortranarray(rng.standard_normal((u + 1, n)) * 0.1)
        ab[u] = 1.0 + 0.2 * u
        ref = scipy.linalg.cholesky_banded(ab)
        cb = solvers.cholesky_band(ab.copy(order="F"))
        np.testing.assert_allclose(cb, ref, rtol=0, atol=1e-13 * np.abs(ref).max())
        work = ab.copy(order="F")
        assert np.shares_memory(solvers.cholesky_band(work), work)  # in place
    # a K with a negative pivot at row 37: LinAlgError, as pbtrf's, naming the pivot
    n, u = 60, 5
    ab = np.asfortranarray(rng.standard_normal((u + 1, n)) * 0.01)
    ab[u] = 1.0
    ab[u, 37] = -1.0
    with pytest.raises(np.linalg.LinAlgError, match="pivot 37 of 60"):
        solvers.cholesky_band(ab.copy(order="F"))
    with pytest.raises(np.linalg.LinAlgError):
        scipy.linalg.cholesky_banded(ab)


def test_an_indefinite_normal_matrix_raises_instead_of_a_silent_lu():
    # a least-squares normal matrix is never indefinite: one that is, also with the
    # ridge, is a defect upstream and must not be solved by another method unannounced
    from estimation.solvers import banded_cholesky

    n, u = 40, 2
    ab = np.zeros((u + 1, n))
    ab[-1] = 2.0
    ab[-2, 1:] = -1.0  # the second-difference matrix: positive definite ...
    ab[-1, 17] = -5.0  # ... until one diagonal entry turns it indefinite
    with pytest.raises(np.linalg.LinAlgError, match="not positive definite.*ridge of 1e-06"):
        banded_cholesky(lambda: ab.copy(), ridge=1e-6)
    ab[-1, 17] = 2.0
    x = banded_cholesky(lambda: ab.copy(), ridge=1e-6)(np.ones(n))
    K = np.diag(np.full(n, 2.0)) - np.diag(np.ones(n - 1), 1) - np.diag(np.ones(n - 1), -1)
    assert np.allclose(K @ x, 1.0, atol=1e-12)


def test_the_compiled_library_cache_is_fully_keyed_and_private(tmp_path, monkeypatch):
    import os

    import clibrary

    # the key moves with the compiler's identity (its --version text), not only its name
    src = b"int f(void) { return 1; }"
    assert clibrary.library_key(src, "/usr/bin/cc\ncc 12.2") != clibrary.library_key(src, "/usr/bin/cc\ncc 13.1")
    assert clibrary.library_key(src, "x") != clibrary.library_key(src + b" ", "x")
    here = clibrary.library_key(src, "x")
    monkeypatch.setattr(clibrary.platform, "machine", lambda: "another-arch")
    assert clibrary.library_key(src, "x") != here  # and with the platform
    monkeypatch.undo()
    # a cache directory others may write to is never loaded from: the scratch directory of
    # this process (0700) is used instead
    shared = tmp_path / "shared"
    shared.mkdir()
    os.chmod(shared, 0o777)
    monkeypatch.setenv("VHOP_CACHE_DIR", str(shared))
    used = clibrary.library_dir()
    assert used != shared and clibrary.private_dir(used)
    assert oct(used.stat().st_mode & 0o777) == oct(0o700)
    own = tmp_path / "own"
    monkeypatch.setenv("VHOP_CACHE_DIR", str(own))
    assert clibrary.library_dir() == own and oct(own.stat().st_mode & 0o077) == oct(0)
