"""The batched filter against filterpy's KalmanFilter, step by step, with the same matrices."""
import numpy as np
import pytest
from filterpy.kalman import KalmanFilter as FilterpyKF

from dmtrack.kalman import KalmanFilter


def test_matches_filterpy_step_by_step():
    rng = np.random.default_rng(3)
    kf = KalmanFilter()
    n = 5
    z0 = np.column_stack([rng.uniform(50, 500, n), rng.uniform(50, 400, n), rng.uniform(0.3, 1.5, n), rng.uniform(20, 120, n)])
    mean, cov = kf.initiate(z0)
    refs = []
    for i in range(n):
        ref = FilterpyKF(dim_x=8, dim_z=4)
        ref.F, ref.H = kf.F.copy(), kf.H.copy()
        ref.x, ref.P = mean[i].copy(), cov[i].copy()
        refs.append(ref)
    for step in range(30):
        Q = kf.process_noise(mean)
        mean, cov = kf.predict(mean, cov)
        z = mean[:, :4] + rng.normal(0, [2, 2, 0.01, 2], (n, 4))
        R = kf.measurement_noise(mean)
        update = step % 4 != 3  # every fourth frame is a miss: predict only
        if update:
            mean, cov = kf.update(mean, cov, z)
        for i, ref in enumerate(refs):
            ref.predict(Q=Q[i])
            if update:
                ref.update(z[i], R=R[i])
            np.testing.assert_allclose(mean[i], ref.x, rtol=0, atol=1e-9)
            np.testing.assert_allclose(cov[i], ref.P, rtol=0, atol=1e-9)


def test_noise_is_height_relative():
    kf = KalmanFilter()
    mean = np.array([[0, 0, 1, 100, 0, 0, 0, 0.0]])
    Q = kf.process_noise(mean)[0]
    assert Q[0, 0] == pytest.approx((100 / 20) ** 2)
    assert Q[4, 4] == pytest.approx((100 / 160) ** 2)
    assert kf.measurement_noise(mean)[0][2, 2] == pytest.approx(0.01)


def test_shape_errors_name_the_expected_shape():
    kf = KalmanFilter()
    with pytest.raises(ValueError, match=r"\(N, 4\)"):
        kf.initiate(np.zeros((3, 5)))
    mean, cov = kf.initiate(np.ones((2, 4)))
    with pytest.raises(ValueError, match="2 tracks but 1"):
        kf.update(mean, cov, np.ones((1, 4)))


def test_innovation_distance_is_the_mahalanobis_distance_of_the_prior():
    """d² = yᵀ S⁻¹ y with S = H P Hᵀ + R, computed here with an explicit inverse; update_with_distance
    returns the same d² and the same posterior as update()."""
    kf = KalmanFilter()
    mean, cov = kf.initiate(np.array([[100.0, 80.0, 0.5, 40.0], [10.0, 20.0, 1.0, 12.0]]))
    mean, cov = kf.predict(mean, cov)
    z = np.array([[104.0, 79.0, 0.52, 41.0], [10.5, 20.0, 1.0, 12.0]])
    R = np.stack([np.diag([(h / 20) ** 2, (h / 20) ** 2, 0.1**2, (h / 20) ** 2]) for h in mean[:, 3]])
    S = cov[:, :4, :4] + R
    y = z - mean[:, :4]
    expect = [y[i] @ np.linalg.inv(S[i]) @ y[i] for i in range(2)]
    m1, c1 = kf.update(mean, cov, z)
    m2, c2, d2 = kf.update_with_distance(mean, cov, z)
    np.testing.assert_allclose(m1, m2)
    np.testing.assert_allclose(c1, c2)
    np.testing.assert_allclose(d2, expect, rtol=1e-9)
