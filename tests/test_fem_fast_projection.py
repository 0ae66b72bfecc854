"""The fast paths of the real-mode and projection stage, each against the plain computation.

``fem.spd_factor`` (diagonal-pivot SuperLU and Sylvester counts), the Ritz shortcut of
``fem.pipeline.project_assembly``, the block Rayleigh-Ritz of ``enrich_basis``, the identity
mass of a mass-orthonormal extrusion, and the basis without the axial contact rows.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
import scipy.sparse as sp
import scipy.sparse.linalg

from fem.cea import complex_modes_projected, complex_modes_reduced
from fem.pipeline import (
    build_wiper,
    enrich_basis,
    modes_up_to,
    project_assembly,
    projection_basis,
    split_parameters,
)
from fem.spd_factor import eigenvalue_count_below, factorize_spd


def _laplacian_2d(n: int) -> sp.csr_matrix:
    """SPD 5-point Laplacian on an n x n grid (fill-in depends on the ordering)."""
    t = sp.diags([-np.ones(n - 1), 2 * np.ones(n), -np.ones(n - 1)], [-1, 0, 1])
    return (sp.kron(sp.identity(n), t) + sp.kron(t, sp.identity(n))).tocsr()


def test_spd_factor_solves_and_fills_less_than_row_pivoting():
    import scipy.sparse.linalg as spla

    A = _laplacian_2d(30)
    lu = factorize_spd(A)
    b = np.sin(np.arange(A.shape[0]))
    np.testing.assert_allclose(A @ lu.solve(b), b, rtol=0, atol=1e-10)
    assert np.array_equal(lu.perm_r, lu.perm_c)  # no row pivot was taken
    assert lu.L.nnz + lu.U.nnz <= spla.splu(A.tocsc()).L.nnz + spla.splu(A.tocsc()).U.nnz


def test_spd_factor_solves_an_indefinite_matrix_with_a_zero_diagonal():
    # symmetric, indefinite, zero diagonal: elimination on the diagonal breaks down, so a
    # row pivot (SuperLU's own, or the fallback) must be taken and the solve stay exact
    A = sp.csr_matrix(np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 2.0], [0.0, 2.0, 1.0]]))
    b = np.array([1.0, 2.0, 3.0])
    np.testing.assert_allclose(A @ factorize_spd(A).solve(b), b, atol=1e-12)


def test_sylvester_count_matches_the_dense_spectrum():
    rng = np.random.default_rng(3)
    K = _laplacian_2d(12)
    M = sp.diags(rng.uniform(0.5, 2.0, K.shape[0])).tocsr()
    lam = scipy.linalg.eigh(K.toarray(), M.toarray(), eigvals_only=True)
    for shift in (0.05, 0.7, 2.3, 5.0):
        assert eigenvalue_count_below(K, M, shift) == int(np.count_nonzero(lam < shift))
    # below the whole spectrum: K - sM is positive definite, nothing is counted
    assert eigenvalue_count_below(K, M, 0.5 * lam[0]) == 0


def test_sylvester_count_is_refused_when_it_cannot_be_trusted():
    K = sp.csr_matrix(np.diag([1.0, 2.0, 3.0]))
    M = sp.identity(3, format="csr")
    assert eigenvalue_count_below(K, M, 2.0) is None  # the shift is an eigenvalue


@pytest.fixture(scope="module")
def coarse_model():
    d, op, fid, _ = split_parameters({"fidelity": "coarse"})
    return build_wiper(d, op, fid)


def test_modes_up_to_finds_every_mode_below_the_cutoff(coarse_model):
    """One Lanczos run sized by the Sylvester count gives the same modes as a generous one."""
    A = coarse_model.assembly
    modes = modes_up_to(A.K_sym, A.M, 1500.0)
    wide = modes_up_to(A.K_sym, A.M, 1500.0 * 1.3).up_to(1500.0)
    assert modes.n_modes == wide.n_modes == eigenvalue_count_below(
        A.K_sym, A.M, (2 * np.pi * 1500.0) ** 2
    )
    np.testing.assert_allclose(modes.frequency_hz, wide.frequency_hz, rtol=1e-10)


def test_blade_mass_of_a_mass_orthonormal_basis_is_exactly_the_line_mass(coarse_model):
    blade = coarse_model.blade
    r = blade.basis.Phi.shape[1]
    expected = sp.kron(blade.line.A0, sp.identity(r))
    assert abs(blade.M - expected).max() == 0.0
    assert blade.M.nnz == expected.nnz


def test_enriched_basis_is_a_ritz_basis(coarse_model):
    A = coarse_model.assembly
    basis = projection_basis(coarse_model)
    B = basis.shapes
    np.testing.assert_allclose(B.T @ (A.M @ B), np.eye(B.shape[1]), atol=1e-9)
    Kr = B.T @ (A.K_sym @ B)
    scale = np.abs(basis.omega2).max()
    np.testing.assert_allclose(Kr, np.diag(basis.omega2), atol=1e-9 * scale)
    assert np.all(np.diff(basis.frequency_hz) >= 0)


def test_enrichment_equals_the_full_rayleigh_ritz(coarse_model):
    """The block shortcut (only the static block diagonalised, the modes taken as exact
    eigenvectors) against Rayleigh-Ritz on the whole union of modes and static vectors,
    with the same rank rule (the code before 14 Dec)."""
    A = coarse_model.assembly
    modes = modes_up_to(A.K_sym, A.M, 1500.0)
    loads = A.contact_stiffness_rows.T.toarray()
    fast = enrich_basis(A.K_sym, A.M, modes, loads)
    Phi = modes.shapes
    X = scipy.sparse.linalg.spsolve(A.K_sym.tocsc(), loads)
    for _ in range(2):
        X = X - Phi @ (Phi.T @ (A.M @ X))
    X = X / np.sqrt(np.einsum("ij,ij->j", X, A.M @ X))
    w, U = scipy.linalg.eigh(X.T @ (A.M @ X))
    keep = w > 1e-10 * w.max()
    Q = np.column_stack([Phi, X @ (U[:, keep] / np.sqrt(w[keep]))])
    lam = scipy.linalg.eigh(Q.T @ (A.K_sym @ Q), Q.T @ (A.M @ Q), eigvals_only=True)
    assert fast.n_modes == lam.size
    dynamic = lam < (2 * np.pi * 2e4) ** 2
    np.testing.assert_allclose(fast.omega2[dynamic], lam[dynamic], rtol=1e-6)


def test_ritz_projection_equals_the_generic_projection(coarse_model):
    A = coarse_model.assembly
    basis = projection_basis(coarse_model)
    band = coarse_model.operating.band_hz
    fast = complex_modes_reduced(*project_assembly(A, basis), basis, band_hz=band,
                                 return_shapes=False)
    plain = complex_modes_projected(A.M, A.C, A.K, basis, band_hz=band, return_shapes=False)
    assert fast.unstable_count == plain.unstable_count > 0
    np.testing.assert_allclose(np.sort_complex(fast.eigenvalues),
                               np.sort_complex(plain.eigenvalues), rtol=1e-7)


def test_axial_rows_add_nothing_to_the_roots(coarse_model):
    """The axial contact rows carry only the transverse friction damping, whose static
    response is in the damping corrections: leaving them out moves no root by more than
    1e-5 relative."""
    A = coarse_model.assembly
    band = coarse_model.operating.band_hz
    roots = {}
    for axial in (False, True):
        b = projection_basis(coarse_model, axial_rows=axial)
        cm = complex_modes_reduced(*project_assembly(A, b), b, band_hz=band, return_shapes=False)
        lam = cm.eigenvalues
        modes = lam[(-2 * lam.real <= np.abs(lam.imag)) & (lam.imag < 2 * np.pi * 100)]
        roots[axial] = np.sort_complex(modes)  # the modes of the chatter band (zeta <= 1)
        roots[(axial, "n")] = b.n_modes
    assert roots[(False, "n")] < roots[(True, "n")]
    np.testing.assert_allclose(roots[False], roots[True], rtol=1e-5)


def test_complex_modes_reduced_checks_shapes():
    from chatter import InvalidParameter

    with pytest.raises(InvalidParameter, match="Kr"):
        complex_modes_reduced(np.eye(2), np.zeros((2, 2)), np.eye(3), np.eye(4)[:, :2])


def test_spd_factor_falls_back_to_row_pivoting_when_the_check_fails(monkeypatch, caplog):
    import logging

    import fem.spd_factor as spd

    A = _laplacian_2d(10)
    monkeypatch.setattr(spd, "_backward_error", lambda A, lu: float("inf"))
    with caplog.at_level(logging.INFO, logger="fem.spd_factor"):
        lu = spd.factorize_spd(A)
    b = np.cos(np.arange(A.shape[0]))
    np.testing.assert_allclose(A @ lu.solve(b), b, atol=1e-10)
    assert "row pivoting" in caplog.text
    assert spd.eigenvalue_count_below(A, sp.identity(A.shape[0]), 1.0) is None


def test_modes_up_to_without_a_trusted_count_finds_the_same_modes(coarse_model, monkeypatch):
    """The fallback (a guessed count grown by 1.5x) gives what the Sylvester-sized run gives."""
    import fem.pipeline as pipeline

    A = coarse_model.assembly
    sized = modes_up_to(A.K_sym, A.M, 1500.0)
    monkeypatch.setattr(pipeline, "eigenvalue_count_below", lambda *a, **k: None)
    guessed = pipeline.modes_up_to(A.K_sym, A.M, 1500.0, k0=40)  # too few: grows twice
    assert guessed.n_modes == sized.n_modes
    np.testing.assert_allclose(guessed.frequency_hz, sized.frequency_hz, rtol=1e-9)
