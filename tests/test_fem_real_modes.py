"""Real modes (fem.real_modes): dense and shift-invert paths, rigid-body modes, bad scaling."""

from __future__ import annotations

import logging

import numpy as np
import pytest
import scipy.linalg
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from chatter.errors import InvalidParameter
from fem.real_modes import RealModes, real_modes, rigid_body_count

TWO_PI = 2.0 * np.pi


def chain(n, *, mass_kg, spring_n_m, free=True):
    """Spring-mass chain; free-free (one rigid mode) or fixed at one end."""
    main = np.full(n, 2.0 * spring_n_m)
    main[-1] = spring_n_m
    if free:
        main[0] = spring_n_m
    K = sp.diags([main, -spring_n_m * np.ones(n - 1), -spring_n_m * np.ones(n - 1)], [0, 1, -1])
    return K.tocsr(), sp.diags(np.full(n, mass_kg)).tocsr()


def fixed_free_chain_hz(n, mass_kg, spring_n_m):
    """Closed form: omega_j = 2 sqrt(k/m) sin((2j - 1) pi / (2 (2n + 1)))."""
    j = np.arange(1, n + 1)
    return (
        2 * np.sqrt(spring_n_m / mass_kg) * np.sin((2 * j - 1) * np.pi / (2 * (2 * n + 1))) / TWO_PI
    )


def plate_lattice(nx, ny, *, mass_kg, bar_n_m):
    """Free-free 2D truss of point masses (3 rigid-body modes in the plane)."""
    rows, cols, vals = [], [], []

    def bar(a, b, dx, dy, k):
        e = np.array([dx, dy]) / np.hypot(dx, dy)
        ke = k * np.outer(e, e)
        for ia, ib, sign in ((a, a, 1), (b, b, 1), (a, b, -1), (b, a, -1)):
            for p in range(2):
                for q in range(2):
                    rows.append(2 * ia + p)
                    cols.append(2 * ib + q)
                    vals.append(sign * ke[p, q])

    for j in range(ny):
        for i in range(nx):
            a = j * nx + i
            if i + 1 < nx:
                bar(a, a + 1, 1, 0, bar_n_m)
            if j + 1 < ny:
                bar(a, a + nx, 0, 1, bar_n_m)
            if i + 1 < nx and j + 1 < ny:
                bar(a, a + nx + 1, 1, 1, 0.5 * bar_n_m)
                bar(a + 1, a + nx, -1, 1, 0.5 * bar_n_m)
    n = 2 * nx * ny
    K = sp.coo_matrix((vals, (rows, cols)), shape=(n, n)).tocsr()
    return K, sp.diags(np.full(n, mass_kg)).tocsr()


@pytest.fixture(scope="module")
def badly_scaled():
    """SI-scaled free-free plate: mass entries 1e-8 kg, stiffness ~1e3 N/m, 640 dofs."""
    K, M = plate_lattice(20, 16, mass_kg=1e-8, bar_n_m=1e3)
    ref = scipy.linalg.eigh(K.toarray(), M.toarray(), eigvals_only=True)
    return K, M, np.sqrt(np.abs(ref)) / TWO_PI


def test_fixed_free_chain_matches_closed_form_dense_and_sparse():
    n, m, k = 700, 0.01, 1e4
    K, M = chain(n, mass_kg=m, spring_n_m=k, free=False)
    K = K.tolil()
    K[0, 0] = 2 * k  # ground spring at node 0
    K = K.tocsr()
    exact = fixed_free_chain_hz(n, m, k)[:12]
    for dense_max in (10**6, 0):
        modes = real_modes(K, M, n_modes=12, dense_max_dofs=dense_max)
        np.testing.assert_allclose(modes.frequency_hz, exact, rtol=1e-9)
        assert modes.n_rigid == 0
        np.testing.assert_allclose(modes.shapes.T @ (M @ modes.shapes), np.eye(12), atol=1e-10)


def test_badly_scaled_free_free_sparse_path(badly_scaled):
    K, M, ref_hz = badly_scaled
    modes = real_modes(K, M, n_modes=15)  # 640 dofs: shift-invert path
    assert modes.n_rigid == 3
    assert np.all(np.abs(modes.frequency_hz[:3]) < 0.01)
    np.testing.assert_allclose(modes.frequency_hz[3:], ref_hz[3:15], rtol=1e-9)
    np.testing.assert_allclose(modes.shapes.T @ (M @ modes.shapes), np.eye(15), atol=1e-8)
    assert modes.max_residual < 1e-6
    rigid, elastic = modes.rigid(), modes.elastic()
    assert (rigid.n_modes, rigid.n_rigid, elastic.n_modes, elastic.n_rigid) == (3, 3, 12, 0)
    # the rigid shapes span translations and the in-plane rotation: K phi ~ 0 on the elastic scale
    assert (
        np.abs(K @ rigid.shapes).max() < 1e-6 * elastic.omega2[0] * np.abs(M @ rigid.shapes).max()
    )


def test_badly_scaled_shift_is_rescued(badly_scaled, caplog):
    """sigma = -1 rad^2/s^2 on this model gives elastic modes wrong in the 4th digit in raw eigsh;
    real_modes detects it by the residual and re-shifts."""
    K, M, ref_hz = badly_scaled
    v0 = np.random.default_rng(0).standard_normal(K.shape[0])  # real_modes' start, seed 0
    raw = spla.eigsh(K, k=12, M=M, sigma=-1.0, which="LM", v0=v0)[0]
    raw_hz = np.sqrt(np.abs(np.sort(raw))) / TWO_PI
    assert np.abs(raw_hz[3:] / ref_hz[3:12] - 1).max() > 1e-7  # the failure guarded against
    with caplog.at_level(logging.INFO, logger="fem.real_modes"):
        modes = real_modes(K, M, n_modes=12, sigma_hz=1.0 / TWO_PI, seed=0)
    assert "re-shifting" in caplog.text
    assert modes.n_rigid == 3 and modes.max_residual < 1e-6
    np.testing.assert_allclose(modes.frequency_hz[3:], ref_hz[3:12], rtol=1e-9)


def test_f_max_path_grows_until_covered(badly_scaled):
    K, M, ref_hz = badly_scaled
    f_max = 0.5 * (ref_hz[40] + ref_hz[41])
    modes = real_modes(K, M, f_max_hz=f_max)
    assert modes.n_modes == 41 and modes.n_rigid == 3
    np.testing.assert_allclose(modes.frequency_hz[3:], ref_hz[3:41], rtol=1e-9)
    assert modes.up_to(ref_hz[10] * 1.0000001).n_modes == 11
    assert modes.first(5).n_rigid == 3


def test_same_seed_same_modes_and_deterministic_sign(badly_scaled):
    K, M, _ = badly_scaled
    a = real_modes(K, M, n_modes=8, seed=3)
    b = real_modes(K, M, n_modes=8, seed=3)
    np.testing.assert_array_equal(a.frequency_hz, b.frequency_hz)
    np.testing.assert_array_equal(a.shapes, b.shapes)
    idx = np.argmax(np.abs(a.shapes), axis=0)
    assert np.all(a.shapes[idx, np.arange(8)] > 0)


def test_rigid_body_count_rules():
    assert rigid_body_count(np.array([1e-4, 2e-4, 35.0, 80.0])) == 2
    assert rigid_body_count(np.array([35.0, 80.0])) == 0
    # relative rule alone, non-SI units: a 1e5 gap
    assert rigid_body_count(np.array([3e-2, 4e-2, 5e3]), abs_tol_hz=0.0) == 2
    assert rigid_body_count(np.array([3e-2, 4e-2, 5.0]), abs_tol_hz=0.0) == 0
    assert rigid_body_count(np.array([])) == 0
    with pytest.raises(InvalidParameter, match="rel_tol"):
        rigid_body_count(np.array([1.0]), rel_tol=-1.0)


def test_bad_input_names_the_field():
    K, M = chain(5, mass_kg=1.0, spring_n_m=1.0)
    with pytest.raises(InvalidParameter, match="n_modes / f_max_hz"):
        real_modes(K, M)
    with pytest.raises(InvalidParameter, match="n_modes"):
        real_modes(K, M, n_modes=6)
    with pytest.raises(InvalidParameter, match="f_max_hz"):
        real_modes(K, M, f_max_hz=-1.0)
    with pytest.raises(InvalidParameter, match="symmetric"):
        real_modes(K + sp.csr_matrix(([0.5], ([0], [1])), shape=(5, 5)), M, n_modes=2)
    with pytest.raises(InvalidParameter, match="M"):
        real_modes(K, sp.eye(4), n_modes=2)
    with pytest.raises(InvalidParameter, match="shapes"):
        RealModes(frequency_hz=np.ones(3), shapes=np.ones((5, 2)), n_rigid=0)
