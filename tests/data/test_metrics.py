import numpy as np
import pytest

from egotraj_data import metrics as M
from egotraj_data.geometry import intrinsics_matrix


def traj(rows):
    return np.asarray(rows, dtype=np.float64)


def test_ade_fde_hand_computed():
    gt = traj([[0, 0, 0], [1, 0, 0], [2, 0, 0]])
    pred = traj([[0, 0, 0], [1, 1, 0], [2, 0, 3]])
    assert M.ade([pred], [gt]) == pytest.approx((0 + 1 + 3) / 3)
    assert M.fde([pred], [gt]) == pytest.approx(3.0)
    # batch mean over samples; reduce=False gives the per-sample values
    per = M.ade([pred, gt], [gt, gt], reduce=False)
    np.testing.assert_allclose(per, [4 / 3, 0])
    assert M.ade(np.stack([pred, gt]), np.stack([gt, gt])) == pytest.approx(2 / 3)


def test_pad_short_prediction_with_last_pose():
    gt = traj([[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]])
    pred = traj([[0, 0, 0], [1, 0, 0]])  # padded to [.., [1,0,0], [1,0,0]]
    assert M.ade([pred], [gt]) == pytest.approx((0 + 0 + 1 + 2) / 4)
    assert M.fde([pred], [gt]) == pytest.approx(2.0)


def test_cut_long_prediction():
    gt = traj([[0, 0, 0], [1, 0, 0]])
    pred = traj([[0, 0, 0], [1, 0, 0], [50, 0, 0]])
    assert M.ade([pred], [gt]) == 0.0 and M.fde([pred], [gt]) == 0.0


def test_geodesic_half_turn_and_degrees():
    gt = np.zeros((1, 2, 6))
    pred = np.zeros((1, 2, 6))
    pred[0, 1, 3] = np.pi  # 180 deg about x at step 1
    assert M.geodesic_distance(pred, gt) == pytest.approx(np.pi / 2)
    assert M.geodesic_distance(pred, gt, degrees=True) == pytest.approx(90.0)


def test_geodesic_quaternion_sign_does_not_matter():
    q = np.array([[0.0, 0.0, np.sin(0.3), np.cos(0.3)]])
    gd = M.geodesic_distance([np.c_[np.zeros((1, 3)), -q]], [np.c_[np.zeros((1, 3)), q]], rotation="quat")
    assert gd == pytest.approx(0.0, abs=1e-7)


def test_geodesic_rpy():
    gt = np.zeros((1, 1, 6))
    pred = np.zeros((1, 1, 6))
    pred[0, 0, 5] = 0.25  # yaw
    assert M.geodesic_distance(pred, gt, rotation="rpy") == pytest.approx(0.25)


def test_2d_metrics_pixels_and_normalised():
    K = intrinsics_matrix(100.0, 100.0, 50.0, 50.0)
    gt = traj([[0, 0, 1], [0, 0, 1]])
    pred = traj([[0.1, 0, 1], [0, 0.2, 1]])  # 10 px and 20 px
    assert M.ade_2d([pred], [gt], K) == pytest.approx(15.0)
    assert M.fde_2d([pred], [gt], K) == pytest.approx(20.0)
    assert M.ade_2d([pred], [gt], K, image_size=(100, 200)) == pytest.approx((0.1 + 0.1) / 2)


def test_invalid_predictions_are_counted_never_silently_skipped():
    gt = [traj([[0, 0, 0]]), traj([[1, 0, 0]])]
    with pytest.raises(ValueError, match="1 of 2 predictions are invalid"):
        M.ade([None, gt[1]], gt)
    with pytest.warns(UserWarning, match="1 of 2 predictions are invalid"):
        assert M.ade([None, gt[1] + [0, 1, 0]], gt, on_invalid="ignore") == 1.0
    rep = M.evaluate([None, gt[1]], gt)
    assert rep["n_invalid"] == 1 and rep["n_valid"] == 1 and rep["ade"] == 0.0


def test_best_of_n():
    gt = [traj([[0, 0, 0], [1, 0, 0]])]
    samples = [[traj([[0, 0, 0], [3, 0, 0]]), traj([[0, 0, 0], [1, 0, 1]]), None]]
    assert M.best_of_n(samples, gt) == pytest.approx(0.5)
    assert M.best_of_n(samples, gt, metric="fde") == pytest.approx(1.0)
    arr = np.zeros((2, 3, 2, 3))
    arr[:, 1] += 1.0
    assert M.best_of_n(arr, np.zeros((2, 2, 3))) == 0.0


def test_evaluate_reports_all_columns_hand_computed():
    K = intrinsics_matrix(100.0, 100.0, 50.0, 50.0)
    gt = [np.c_[traj([[0, 0, 1], [0, 0, 1]]), np.zeros((2, 3))]]
    pred = [np.c_[traj([[0.1, 0, 1], [0, 0.2, 1]]), traj([[0, 0, 0], [0.3, 0, 0]])]]  # 10 / 20 px, 0 / 0.3 rad
    rep = M.evaluate(pred, gt, K=K, image_size=(100, 100))
    assert set(rep) >= {"ade", "fde", "ade_2d", "fde_2d", "gd_rad", "gd_deg", "n_invalid"}
    assert rep["ade"] == pytest.approx(0.15) and rep["fde"] == pytest.approx(0.2)
    assert rep["ade_2d"] == pytest.approx(0.15) and rep["fde_2d"] == pytest.approx(0.2)  # normalised by the size
    assert rep["gd_rad"] == pytest.approx(0.15) and rep["gd_deg"] == pytest.approx(np.degrees(0.15))
    assert rep["n_invalid"] == 0


def test_mismatched_counts_raise():
    with pytest.raises(ValueError, match="2 predictions for 1 ground truths"):
        M.ade([traj([[0, 0, 0]])] * 2, [traj([[0, 0, 0]])])
