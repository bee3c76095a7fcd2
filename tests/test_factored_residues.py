"""The residues of a Floquet mode, c_m b_(k-m): the factor fit and its map."""
import numpy as np
import pytest

from estimation.factored_residues import exponent_families, factored_residue_map, rank_one_factors

WP = 2 * np.pi / 0.33
LAM = -0.5 + 2j * np.pi * 0.666  # the VHOP's slow exponent (rad/s)


def vhop_like_labels():
    # as on the VHOP at n_h 15, band 5.2 Hz: harmonic k reaches the poles m = k - l of the
    # input couplings l in -1..2, those of one harmonic's band edge outside it
    rows = []
    for k in range(-1, 8):
        for l in range(-1, 3):
            m = k - l
            if m >= 0:
                rows.append((k, 0, m, int(l in (0, 1, 2) or k < 3)))
    return np.array(rows)


def test_rank_one_factors_recover_exact_products_with_missing_entries():
    rng = np.random.default_rng(0)
    labels = vhop_like_labels()
    k, m = labels[:, 0], labels[:, 2]
    l = k - m
    c = rng.normal(size=m.max() + 1) + 1j * rng.normal(size=m.max() + 1)
    b = rng.normal(size=4) + 1j * rng.normal(size=4)
    r = c[m] * b[l + 1]
    w = rng.uniform(0.5, 2.0, len(r))
    cf, bf = rank_one_factors(m, l, r, w)
    ms, ls = np.unique(m), np.unique(l)
    fit = cf[np.searchsorted(ms, m)] * bf[np.searchsorted(ls, l)]
    assert np.max(np.abs(fit - r)) < 1e-10 * np.max(np.abs(r))
    # b is 1 where its products carry the most weighted power; c carries the scale
    assert np.sum(bf == 1.0) == 1


def test_the_map_holds_the_shorter_side_and_keeps_band_edges_free():
    rng = np.random.default_rng(1)
    labels = vhop_like_labels()
    k, m, inside = labels[:, 0], labels[:, 2], labels[:, 3] == 1
    c = rng.normal(size=m.max() + 1) + 1j * rng.normal(size=m.max() + 1)
    b = rng.normal(size=4) + 1j * rng.normal(size=4)
    r = c[m] * b[k - m + 1]
    r[~inside] = rng.normal(size=(~inside).sum())  # band-edge residues stand for anything
    T = factored_residue_map(labels, r, np.eye(2 * len(r)), [LAM])
    n_m = len(np.unique(m[inside]))
    assert T.shape == (len(r), n_m + (~inside).sum())  # c_m unknown, b held
    p, *_ = np.linalg.lstsq(T, r, rcond=None)
    assert np.max(np.abs(T @ p - r)) < 1e-9 * np.max(np.abs(r))
    # each band-edge residue is its own unknown
    edge = T[~inside][:, n_m:]
    assert np.array_equal(np.abs(edge), np.eye((~inside).sum()))
    assert np.all(T[inside][:, n_m:] == 0)


def test_noisy_residues_factor_closer_to_the_truth():
    # residues with noise of known variance: the held side b comes from all of them, and
    # the c_m solved again from the same noisy data (here: least squares on r) are
    # closer to the truth than the free residues, by about sqrt(residues / unknowns)
    rng = np.random.default_rng(2)
    labels = vhop_like_labels()
    labels[:, 3] = 1
    k, m = labels[:, 0], labels[:, 2]
    c = np.exp(-0.4 * np.arange(m.max() + 1)) * np.exp(1j * rng.uniform(0, 6, m.max() + 1))
    b = np.array([0.3, 1.0, -0.6j, 0.2])
    truth = c[m] * b[k - m + 1]
    errs = []
    for seed in range(20):
        noise = 0.02 * (rng.normal(size=len(truth)) + 1j * rng.normal(size=len(truth)))
        r = truth + noise
        T = factored_residue_map(labels, r, 0.02 ** 2 * np.eye(2 * len(r)), [LAM])
        p, *_ = np.linalg.lstsq(T, r, rcond=None)
        errs.append((np.linalg.norm(T @ p - truth), np.linalg.norm(noise)))
    factored, free = np.mean(errs, axis=0)
    assert factored < 0.75 * free, (factored, free)


def test_a_near_real_pair_is_one_mode():
    lam = -2.0 + 0.003j
    assert exponent_families([np.conj(lam), lam]).tolist() == [0, 0]
    assert exponent_families([np.conj(LAM), LAM]).tolist() == [0, 1]
    # the two poles' residues are fitted as their sum, and share it
    labels = np.array([(k, e, m, 1) for k in range(-1, 3) for m in range(0, 3) for e in (0, 1)])
    rng = np.random.default_rng(3)
    c, b = rng.normal(size=3) + 0j, rng.normal(size=6) + 0j
    total = c[labels[:, 2]] * b[labels[:, 0] - labels[:, 2] + 3]
    split = np.repeat(rng.uniform(0, 1, len(total) // 2), 2)
    r = np.where(labels[:, 1] == 0, split, 1 - split) * total  # any split of each pair
    T = factored_residue_map(labels, r, np.eye(2 * len(r)), [np.conj(lam), lam])
    p, *_ = np.linalg.lstsq(T, r, rcond=None)
    fit = T @ p
    assert np.allclose(fit[0::2] + fit[1::2], total[0::2], atol=1e-10)  # total: the pair's
    assert np.allclose(fit[0::2], fit[1::2])


def test_bad_shapes_are_refused():
    labels = vhop_like_labels()
    with pytest.raises(ValueError, match="must describe the same residues"):
        factored_residue_map(labels, np.ones(len(labels) - 1), np.eye(2 * len(labels)), [LAM])
    # nothing to factor: as many unknowns as residues
    assert factored_residue_map(labels[:2], np.ones(2), np.eye(4), [LAM]) is None
