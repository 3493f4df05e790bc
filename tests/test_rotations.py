"""Rotations: Rodrigues, quaternions, square root of a rotation (ibsolver.rotations)."""
import numpy as np
import pytest

from ibsolver import rotations as rot

RNG = np.random.default_rng(12345)


def _random_vectors(n, max_angle):
    v = RNG.normal(size=(n, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    return v * RNG.uniform(0, max_angle, size=(n, 1))


def test_rodrigues_orthogonal_and_matches_exponential():
    from scipy.linalg import expm
    th = np.concatenate([_random_vectors(50, 3.1), _random_vectors(10, 1e-6), np.zeros((1, 3))])
    R = rot.rodrigues(th)
    err_orth = np.abs(np.einsum("nij,nkj->nik", R, R) - np.eye(3)).max()
    assert err_orth < 1e-14, f"R R^T - I = {err_orth:.2e}"
    assert np.all(np.linalg.det(R) > 0)
    err = max(np.abs(R[k] - expm(rot.skew(th[k]))).max() for k in range(len(th)))
    assert err < 1e-13, f"rodrigues vs expm: {err:.2e}"
    err1 = max(np.abs(rot.rodrigues1(t) - rot.rodrigues(t)).max() for t in th)
    assert err1 < 1e-15, f"rodrigues1 vs rodrigues: {err1:.2e}"


def test_quaternion_round_trip_all_branches():
    # angles near pi exercise the x/y/z branches of Shepperd's method
    th = np.concatenate([_random_vectors(40, 3.0), _random_vectors(20, 1.0) * 0 + np.pi * np.eye(3)[RNG.integers(0, 3, 20)] * 0.999])
    R = rot.rodrigues(th)
    q = rot.quat_from_matrix(R)
    assert np.all(q[:, 0] >= 0)
    err = np.abs(rot.matrix_from_quat(q) - R).max()
    assert err < 1e-14, f"R(q(R)) - R = {err:.2e}"
    err_log = np.abs(rot.rotation_vector(R) - th).max()
    assert err_log < 1e-12, f"log(exp(theta)) - theta = {err_log:.2e}"


def test_sqrt_rotation_is_half_angle_same_axis():
    th = _random_vectors(100, 3.0)
    S = rot.sqrt_rotation(rot.rodrigues(th))
    assert np.abs(S @ S - rot.rodrigues(th)).max() < 1e-14
    err = np.abs(rot.rotation_vector(S) - th / 2).max()
    assert err < 1e-13, f"sqrt: half-angle error {err:.2e}"


def test_rotate_frames_keeps_triads_orthonormal():
    D = rot.rodrigues(_random_vectors(30, 3.0))
    for _ in range(1000):
        D = rot.rotate_frames(D, _random_vectors(30, 0.3))
    err = np.abs(np.einsum("nij,nkj->nik", D, D) - np.eye(3)).max()
    assert err < 1e-12, f"orthonormality drift after 1000 rotations: {err:.2e}"


def test_cross_matches_numpy():
    a, b = RNG.normal(size=(7, 3)), RNG.normal(size=(7, 3))
    assert np.abs(rot.cross(a, b) - np.cross(a, b)).max() < 1e-15


def test_orthonormalize_rejects_reflections():
    with pytest.raises(ValueError, match="left-handed"):
        rot.orthonormalize(-np.eye(3)[None])
