"""The synthetic world's Aria glasses: an RGB camera with a FISHEYE624 lens mounted sideways on a device frame.

The world's cameras (``Take.camera``) are *upright* pinhole cameras (OpenCV axes, the image as the person sees
it). A real Aria RGB sensor is mounted turned 90°: its raw image is the upright one turned 90°
counter-clockwise, and the Ego-Exo4D MP4s turn it back (clockwise). The sensor camera is therefore
``T_world_sensor = T_world_upright · T_upright_sensor``, and the device (the MPS trajectory's frame) is
``T_world_device = T_world_sensor · T_device_sensor⁻¹`` with a fixed, realistic ``T_device_sensor``.
"""

from __future__ import annotations

import json

import numpy as np
from egotraj_builders.readers.aria import R_UPRIGHT_FROM_SENSOR, scale_params
from scipy.spatial.transform import Rotation

from egotraj_data.geometry import matrix_to_quat, se3

#: FISHEYE624 parameters of the synthetic RGB camera for the 1408² image, of the order of real Aria ones
RGB_PARAMS_1408 = np.array([609.4, 706.3, 704.2, 0.40, -0.45, -0.05, 1.2, -1.6, 0.6,
                            1e-4, -2e-4, -3e-4, 1e-4, 2e-4, -1e-4])
RGB_VALID_RADIUS_1408 = 707.5  # projectaria-tools' RGB image circle (1415 at 2880)
#: the RGB camera on the device: tilted down ~39° and a few millimetres off the device origin
T_DEVICE_RGB = se3(Rotation.from_rotvec([0.68, 0.02, 0.01]).as_matrix(), np.array([-0.0044, -0.0120, -0.0051]))
T_UPRIGHT_SENSOR = se3(R_UPRIGHT_FROM_SENSOR, np.zeros(3))
DEVICE_CLOCK_ORIGIN_NS = 113_585_202_412_000  # the device clock at the start of a synthetic take


def rgb_params(width: int) -> np.ndarray:
    """The RGB camera's FISHEYE624 parameters for a ``width``-pixel square image."""
    return scale_params(RGB_PARAMS_1408, width / 1408)


def sensor_poses(T_world_upright: np.ndarray) -> np.ndarray:
    """(..., 4, 4) poses of the sideways sensor camera whose upright image the world's camera sees."""
    return T_world_upright @ T_UPRIGHT_SENSOR


def device_poses(T_world_upright: np.ndarray) -> np.ndarray:
    """(..., 4, 4) ``T_world_device`` of the glasses whose RGB camera gives the upright camera ``T_world_upright``."""
    return sensor_poses(T_world_upright) @ np.linalg.inv(T_DEVICE_RGB)


def _mps_pose(T: np.ndarray) -> dict:
    q = matrix_to_quat(T[:3, :3])  # x, y, z, w
    return {"Translation": T[:3, 3].tolist(), "UnitQuaternion": [float(q[3]), q[:3].tolist()]}


def online_calibration_lines(tracking_us: list[int], *, image_sizes: bool = True) -> str:
    """``online_calibration.jsonl`` text: a record per time with the RGB and SLAM cameras (1408² RGB params)."""
    slam = [0.0] * 15
    slam[:3] = [241.5, 318.4, 237.4]
    lines = []
    for t in tracking_us:
        cams = [{"Calibrated": True, "Label": "camera-rgb", "SerialNumber": "synthetic-rgb",
                 "Projection": {"Name": "FisheyeRadTanThinPrism", "Description": "see FisheyeRadTanThinPrism.h",
                                "Params": RGB_PARAMS_1408.tolist()}, "T_Device_Camera": _mps_pose(T_DEVICE_RGB)}]
        cams += [{"Calibrated": True, "Label": label, "SerialNumber": f"synthetic-{label}",
                  "Projection": {"Name": "FisheyeRadTanThinPrism", "Params": slam},
                  "T_Device_Camera": _mps_pose(se3(np.eye(3), np.array([sign * 0.05, 0.0, 0.0])))}
                 for label, sign in (("camera-slam-left", 1), ("camera-slam-right", -1))]
        rec = {"utc_timestamp_ns": -1, "tracking_timestamp_us": int(t), "ImuCalibrations": [],
               "CameraCalibrations": cams}
        if image_sizes:
            rec["ImageSizes"] = {"camera-rgb": [1408, 1408], "camera-slam-left": [640, 480],
                                 "camera-slam-right": [640, 480]}
        lines.append(json.dumps(rec))
    return "\n".join(lines) + "\n"


CLOSED_LOOP_HEADER = ("graph_uid,tracking_timestamp_us,utc_timestamp_ns,tx_world_device,ty_world_device,"
                      "tz_world_device,qx_world_device,qy_world_device,qz_world_device,qw_world_device,"
                      "device_linear_velocity_x_device,device_linear_velocity_y_device,"
                      "device_linear_velocity_z_device,angular_velocity_x_device,angular_velocity_y_device,"
                      "angular_velocity_z_device,gravity_x_world,gravity_y_world,gravity_z_world,quality_score,"
                      "geo_available,tx_ecef_device,ty_ecef_device,tz_ecef_device,qx_ecef_device,qy_ecef_device,"
                      "qz_ecef_device,qw_ecef_device")


def closed_loop_csv(tracking_us: np.ndarray, T_world_device: np.ndarray) -> str:
    """``closed_loop_trajectory.csv`` text for poses at ``tracking_us`` (device clock, microseconds)."""
    q = matrix_to_quat(T_world_device[:, :3, :3])
    dt = np.gradient(tracking_us.astype(float) / 1e6)
    vel = np.gradient(T_world_device[:, :3, 3], axis=0) / dt[:, None]
    v_dev = np.einsum("nji,nj->ni", T_world_device[:, :3, :3], vel)  # world velocity in device axes
    rows = [CLOSED_LOOP_HEADER]
    for k, t in enumerate(tracking_us):
        p = T_world_device[k, :3, 3]
        rows.append(",".join(["00000000-0000-0000-0000-000000000001", str(int(t)), "-1",
                              *(f"{x:.9f}" for x in p), *(f"{x:.9f}" for x in q[k]), *(f"{x:.6f}" for x in v_dev[k]),
                              "0", "0", "0", "0", "0", "-9.81", "1.0", "0", "", "", "", "", "", "", ""]))
    return "\n".join(rows) + "\n"
