"""Line extraction from 2D scans: vertical planes, their covariance, gaps, short and grazing lines."""

import numpy as np
import pytest

from calibtool.errors import FrontendError
from calibtool.frontend.lines import extract_lines, fit_line, line_plane_covariance
from calibtool.frontend.settings import LineSettings


def _scan_of_room(rng, half_x=3.0, half_y=2.0, sensor_xy=(0.4, -0.3), noise_m=0.01, step_rad=np.radians(1)):
    """A 360 deg scan (z = 0) from ``sensor_xy`` inside an axis-aligned rectangular room."""
    angles = np.arange(-np.pi, np.pi, step_rad)
    d = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    sx, sy = sensor_xy
    with np.errstate(divide="ignore"):
        tx = np.where(d[:, 0] > 0, (half_x - sx) / d[:, 0], (-half_x - sx) / d[:, 0])
        ty = np.where(d[:, 1] > 0, (half_y - sy) / d[:, 1], (-half_y - sy) / d[:, 1])
    r = np.minimum(np.abs(tx), np.abs(ty)) + rng.normal(0.0, noise_m, len(angles))
    return np.c_[d * r[:, None], np.zeros(len(angles))]


def test_the_four_walls_of_a_room_are_found_as_vertical_planes():
    rng = np.random.default_rng(3)
    sx, sy = 0.4, -0.3
    P = _scan_of_room(rng, sensor_xy=(sx, sy))
    lines = extract_lines(P, "laser", 7, LineSettings())
    assert len(lines) == 4
    # walls x = +-3, y = +-2 seen from (sx, sy): normals towards the sensor, d = distance
    truth = {(-1, 0): 3.0 - sx, (1, 0): 3.0 + sx, (0, -1): 2.0 - sy, (0, 1): 2.0 + sy}
    for obs in lines:
        n = obs.coeffs[:3]
        assert obs.coeffs[2] == 0.0 and abs(np.linalg.norm(n) - 1.0) < 1e-12 and obs.coeffs[3] >= 0
        key = (int(np.round(n[0])), int(np.round(n[1])))
        sigma = np.sqrt(np.diag(obs.covariance))
        assert abs(obs.coeffs[3] - truth[key]) < 4 * sigma[3] + 1e-3, (key, obs.coeffs, sigma)
        assert 0.005 < obs.rms_m < 0.015
        assert obs.n_inliers >= 40 and obs.stamp_ns == 7 and obs.sensor == "laser"
        assert obs.extent_m[0] > 0.5 and obs.extent_m[1] == 0.0


def test_the_covariance_leaves_the_tilt_to_its_prior_and_matches_the_scatter_of_repeated_fits():
    rng = np.random.default_rng(11)
    settings = LineSettings(tilt_sigma_rad=0.4)
    x = np.linspace(-1.0, 1.5, 120)
    fits, covs = [], []
    for _ in range(300):
        pts = np.c_[x, 2.0 + rng.normal(0.0, 0.01, len(x))]  # the wall y = 2, normal (0, -1), d = 2
        fit = fit_line(pts)
        fits.append([fit.normal_xy[0], fit.d_m])
        covs.append(line_plane_covariance(fit, settings.tilt_sigma_rad))
    fits_a, cov = np.array(fits), np.mean(covs, axis=0)
    assert np.allclose(cov[2, 2], 0.4**2) and np.allclose(cov[2, [0, 1, 3]], 0.0)  # tilt: e_z, unmeasured
    empirical = np.cov(fits_a.T)
    assert empirical[0, 0] == pytest.approx(cov[0, 0], rel=0.25)  # the normal's turn within the scan
    assert empirical[1, 1] == pytest.approx(cov[3, 3], rel=0.25)  # the offset
    assert empirical[0, 1] == pytest.approx(cov[0, 3], rel=0.4)  # correlated: the centroid is off-foot
    assert np.linalg.matrix_rank(covs[0], tol=1e-14) == 3  # nothing along the normal's length


def test_gaps_split_a_line_and_short_pieces_are_dropped():
    rng = np.random.default_rng(5)
    long_a = np.c_[np.linspace(-3.0, -0.5, 60), np.full(60, 2.0)]
    long_b = np.c_[np.linspace(0.5, 3.0, 60), np.full(60, 2.0)]  # collinear, 1 m gap
    stub = np.c_[np.full(25, 1.0), np.linspace(-0.6, -0.5, 25)]  # 10 cm: a table leg's face
    P = np.r_[long_a, long_b, stub] + rng.normal(0.0, 0.003, (145, 2))
    lines = extract_lines(np.c_[P, np.zeros(len(P))], "laser", 0, LineSettings())
    assert len(lines) == 2
    xs = sorted(float(o.centroid_xyz[0]) for o in lines)
    assert xs == pytest.approx([-1.75, 1.75], abs=0.05)
    merged = extract_lines(np.c_[P, np.zeros(len(P))], "laser", 0, LineSettings(max_gap_m=2.0))
    assert len(merged) == 1 and merged[0].n_inliers == 120


def test_a_wall_seen_at_grazing_incidence_is_not_a_line():
    rng = np.random.default_rng(8)
    x = np.linspace(3.0, 8.0, 80)  # the wall y = 0.2 seen from the origin, beams within 4 deg of it
    P = np.c_[x, 0.2 + rng.normal(0.0, 0.003, 80), np.zeros(80)]
    assert extract_lines(P, "laser", 0, LineSettings()) == []
    assert len(extract_lines(P, "laser", 0, LineSettings(min_incidence_rad=0.0))) == 1


def test_extraction_is_deterministic_and_does_not_modify_its_input():
    P = _scan_of_room(np.random.default_rng(1))
    before = P.copy()
    a = extract_lines(P, "laser", 0, LineSettings())
    b = extract_lines(P, "laser", 0, LineSettings())
    assert np.array_equal(P, before)
    assert [o.coeffs.tolist() for o in a] == [o.coeffs.tolist() for o in b]


def test_a_line_fit_needs_three_points():
    with pytest.raises(FrontendError, match="at least 3 points"):
        fit_line([[0.0, 0.0], [1.0, 0.0]])
