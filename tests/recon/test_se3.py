import numpy as np
import pytest
from scipy.linalg import polar
from scipy.spatial.transform import Rotation

from recon.se3 import (
    check_transform,
    invert_transform,
    orthonormalize_rotation,
    rotation_about_axis,
    rotation_of,
    transform_directions,
    transform_from,
    transform_points,
    translation_of,
)


def random_transform(rng):
    return transform_from(Rotation.random(random_state=rng).as_matrix(), rng.uniform(-2, 2, 3))


class TestCheckTransform:
    def test_smoke(self):
        T = check_transform(np.eye(4).tolist())
        assert T.dtype == np.float64 and T.shape == (4, 4)

    def test_returns_copy(self):
        T_in = np.eye(4)
        T = check_transform(T_in)
        T[0, 3] = 5.0
        assert T_in[0, 3] == 0.0

    @pytest.mark.parametrize(
        "bad, match",
        [
            (np.eye(3), r"T_L_R: expected a \(4, 4\)"),
            (np.where(np.eye(4) == 1, np.nan, 0.0), "T_L_R: contains non-finite"),
            (np.vstack([np.eye(4)[:3], [0, 0, 1, 1]]), r"T_L_R: last row must be \[0, 0, 0, 1\]"),
            (np.diag([1.0, 1.0, 1.01, 1.0]), "T_L_R: rotation part is not orthonormal"),
            (np.diag([1.0, 1.0, -1.0, 1.0]), "T_L_R: rotation part has det -1"),
        ],
    )
    def test_exceptions(self, bad, match):
        with pytest.raises(ValueError, match=match):
            check_transform(bad, "T_L_R")

    def test_tolerance(self):
        T = np.eye(4)
        T[0, 0] += 1e-8  # within 1e-6
        check_transform(T)


class TestTransformFrom:
    def test_smoke(self):
        T = transform_from(np.eye(3), [1.0, 2.0, 3.0])
        np.testing.assert_array_equal(T[:3, 3], [1, 2, 3])

    def test_parts(self):
        rng = np.random.default_rng(1)
        R = Rotation.random(random_state=rng).as_matrix()
        t = rng.normal(size=3)
        T = transform_from(R, t)
        np.testing.assert_array_equal(rotation_of(T), R)
        np.testing.assert_array_equal(translation_of(T), t)

    def test_exceptions(self):
        with pytest.raises(ValueError, match=r"R: expected shape \(3, 3\)"):
            transform_from(np.eye(4), np.zeros(3))
        with pytest.raises(ValueError, match=r"t: expected shape \(3,\)"):
            transform_from(np.eye(3), np.zeros(4))
        with pytest.raises(ValueError, match="not orthonormal"):
            transform_from(2 * np.eye(3), np.zeros(3))


class TestInvertAndCompose:
    def test_smoke(self):
        np.testing.assert_array_equal(invert_transform(np.eye(4)), np.eye(4))

    def test_inverse_round_trip(self):
        rng = np.random.default_rng(2)
        for _ in range(20):
            T_A_B = random_transform(rng)
            T_B_A = invert_transform(T_A_B)
            np.testing.assert_allclose(T_A_B @ T_B_A, np.eye(4), atol=1e-14)
            np.testing.assert_allclose(T_B_A, np.linalg.inv(T_A_B), atol=1e-13)

    def test_compose_points(self):
        rng = np.random.default_rng(3)
        T_A_B, T_B_C = random_transform(rng), random_transform(rng)
        P_C = rng.normal(size=(50, 3))
        P_A = transform_points(T_A_B, transform_points(T_B_C, P_C))
        np.testing.assert_allclose(transform_points(T_A_B @ T_B_C, P_C), P_A, atol=1e-13)
        np.testing.assert_allclose(transform_points(invert_transform(T_A_B @ T_B_C), P_A), P_C, atol=1e-13)

    def test_exceptions(self):
        with pytest.raises(ValueError, match="T_A_B: expected a"):
            invert_transform(np.eye(3))


class TestTransformPoints:
    def test_smoke(self):
        T = transform_from(np.eye(3), [1.0, 0.0, 0.0])
        np.testing.assert_array_equal(transform_points(T, [0.0, 0.0, 0.0]), [1, 0, 0])

    def test_shapes(self):
        T = random_transform(np.random.default_rng(4))
        assert transform_points(T, np.zeros(3)).shape == (3,)
        assert transform_points(T, np.zeros((7, 3))).shape == (7, 3)
        assert transform_points(T, np.zeros((0, 3))).shape == (0, 3)
        assert transform_directions(T, np.zeros((7, 3))).shape == (7, 3)

    def test_exceptions(self):
        with pytest.raises(ValueError, match=r"P_B: expected shape \(N, 3\)"):
            transform_points(np.eye(4), np.zeros((5, 2)))
        with pytest.raises(ValueError, match=r"d_B: expected shape"):
            transform_directions(np.eye(4), np.zeros(2))

    def test_matches_homogeneous_product(self):
        rng = np.random.default_rng(5)
        T = random_transform(rng)
        P = rng.normal(size=(10, 3))
        P_h = np.c_[P, np.ones(10)] @ T.T
        np.testing.assert_allclose(transform_points(T, P), P_h[:, :3], atol=1e-14)
        d_h = np.c_[P, np.zeros(10)] @ T.T  # directions: w = 0, translation drops out
        np.testing.assert_allclose(transform_directions(T, P), d_h[:, :3], atol=1e-14)


class TestOrthonormalizeRotation:
    def test_smoke(self):
        np.testing.assert_allclose(orthonormalize_rotation(np.eye(3)), np.eye(3), atol=1e-15)

    def test_exceptions(self):
        with pytest.raises(ValueError, match="finite"):
            orthonormalize_rotation(np.full((3, 3), np.nan))

    def test_perturbed_is_repaired_and_closest(self):
        rng = np.random.default_rng(6)
        for _ in range(20):
            R_true = Rotation.random(random_state=rng).as_matrix()
            R_noisy = np.round(R_true, 4) + rng.normal(scale=1e-4, size=(3, 3))
            R = orthonormalize_rotation(R_noisy)
            np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-14)
            assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-14)
            # Independent ground truth: the orthogonal polar factor is the nearest orthogonal matrix.
            np.testing.assert_allclose(R, polar(R_noisy)[0], atol=1e-12)
            # and no nearby rotation is closer
            best = np.linalg.norm(R - R_noisy)
            for _ in range(20):
                R_other = Rotation.from_rotvec(rng.normal(scale=1e-3, size=3)).as_matrix() @ R
                assert np.linalg.norm(R_other - R_noisy) >= best

    def test_reflection_becomes_rotation(self):
        R = orthonormalize_rotation(np.diag([1.0, 1.0, -1.0]) + 1e-3)
        assert np.linalg.det(R) == pytest.approx(1.0)


class TestRotationAboutAxis:
    def test_smoke(self):
        R = rotation_about_axis([0, 0, 1], np.pi / 2)
        np.testing.assert_allclose(R @ [1, 0, 0], [0, 1, 0], atol=1e-15)  # right-handed: x -> y

    def test_matches_scipy(self):
        rng = np.random.default_rng(7)
        for _ in range(20):
            axis = rng.normal(size=3)
            angle = rng.uniform(-np.pi, np.pi)
            expected = Rotation.from_rotvec(angle * axis / np.linalg.norm(axis)).as_matrix()
            np.testing.assert_allclose(rotation_about_axis(3.0 * axis, angle), expected, atol=1e-14)

    def test_exceptions(self):
        with pytest.raises(ValueError, match="axis: must be non-zero"):
            rotation_about_axis([0, 0, 0], 1.0)
        with pytest.raises(ValueError, match="axis: expected"):
            rotation_about_axis([0, 1], 1.0)
        with pytest.raises(ValueError, match="angle_rad"):
            rotation_about_axis([0, 0, 1], np.inf)


def test_rotation_angle_is_the_angle_the_rotation_was_built_with():
    """Rotations made from known axis-angles (scipy), near 0, mid-range and near pi; one or a batch."""
    from scipy.spatial.transform import Rotation

    from recon.se3 import rotation_angle

    rng = np.random.default_rng(3)
    angles = np.concatenate([[1e-9, 1e-6, 1e-3], rng.uniform(0.0, np.pi, 50), [np.pi - 1e-6]])
    axes = rng.normal(size=(angles.size, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    R = Rotation.from_rotvec(axes * angles[:, None]).as_matrix()
    np.testing.assert_allclose(rotation_angle(R), angles, rtol=1e-9, atol=1e-12)
    assert isinstance(rotation_angle(R[5]), float) and abs(rotation_angle(R[5]) - angles[5]) < 1e-12
    assert rotation_angle(np.eye(3)) == 0.0
