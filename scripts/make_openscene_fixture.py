"""Writes the OpenScene fixture of tests/fixtures/openscene/ (run once; the files are committed).

The layout and the frame dicts follow NAVSIM's OpenScene logs as navsim's `SceneLoader` reads them
(`navsim_logs/<split>/<log>.pkl`: a pickled list of frame dicts at 2 Hz; `sensor_blobs/<split>/<data_path>`: the
camera JPEGs). Made-up content, small: one log `fixture_log` of 17 frames (an ego at 8 m/s on a gentle left curve,
a vehicle ahead and a pedestrian), frame 4 without roadblock ids (navsim drops that window), and 64 x 36 JPEGs for
the three front cameras of frames 3, 5 and 6 (the current frames of the windows kept with frame_interval 1).
numpy arrays where OpenScene has them (translations, quaternions, boxes, calibrations, a unicode array of names),
Python lists elsewhere; pickle protocol 4.

Needs numpy and Pillow (the project's .venv has both: `bash scripts/setup.sh`):

    .venv/bin/python scripts/make_openscene_fixture.py tests/fixtures/openscene
"""
import math
import os
import pickle
import sys

import numpy as np
from PIL import Image

out = sys.argv[1]
SPLIT = "mini"
LOG = "fixture_log"
N = 17
W, H = 64, 36
CAMS = ["CAM_F0", "CAM_L0", "CAM_L1", "CAM_L2", "CAM_R0", "CAM_R1", "CAM_R2", "CAM_B0"]
# Camera yaw (deg, left positive) of each camera about the lidar's z axis.
CAM_YAW = {"CAM_F0": 0, "CAM_L0": 55, "CAM_L1": 110, "CAM_L2": 150, "CAM_R0": -55, "CAM_R1": -110, "CAM_R2": -150, "CAM_B0": 180}
WITH_IMAGES = {3, 5, 6}


def token(i):
    return f"{0xA000 + i:04x}" + "5eed" * 3


def quaternion(yaw):
    return np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)], dtype=np.float64)


def cam_rotation(yaw_deg):
    # Camera axes (x right, y down, z forward) in the lidar frame (x forward, y left, z up), turned by yaw.
    y = math.radians(yaw_deg)
    c, s = math.cos(y), math.sin(y)
    forward = np.array([c, s, 0.0])
    right = np.array([s, -c, 0.0])
    down = np.array([0.0, 0.0, -1.0])
    return np.stack([right, down, forward], axis=1)


def ego_pose(i):
    # A left curve of radius 200 m at 8 m/s, starting at (664000, 3997000) heading east-north-east.
    t = 0.5 * i
    r, v, h0 = 200.0, 8.0, 0.3
    a = v * t / r
    x = 664000.0 + r * (math.sin(h0 + a) - math.sin(h0))
    y = 3997000.0 - r * (math.cos(h0 + a) - math.cos(h0))
    return x, y, h0 + a


frames = []
for i in range(N):
    x, y, h = ego_pose(i)
    cams = {}
    for name in CAMS:
        cams[name] = {
            "data_path": f"{LOG}/{name}/{token(i)}.jpg",
            "sensor2lidar_rotation": cam_rotation(CAM_YAW[name]),
            "sensor2lidar_translation": np.array([1.5, 0.0, 1.6]) if name != "CAM_B0" else np.array([0.0, 0.0, 1.6]),
            "cam_intrinsic": np.array([[51.5, 0.0, 32.0], [0.0, 51.5, 18.0], [0.0, 0.0, 1.0]]),
            "distortion": np.array([-0.35, 0.11, 0.0, 0.0, 0.0]),
        }
    frames.append(
        {
            "token": token(i),
            "frame_idx": i,
            "timestamp": 1620848172000000 + 500000 * i,
            "log_name": LOG,
            "log_token": "0" * 16,
            "scene_name": f"{LOG}-scene",
            "scene_token": "1" * 16,
            "map_location": "us-nv-las-vegas-strip",
            "roadblock_ids": [] if i == 4 else ["rb_100", "rb_101"],
            "vehicle_name": "veh-00",
            "ego2global_translation": np.array([x, y, 600.0]),
            "ego2global_rotation": quaternion(h),
            "ego_dynamic_state": [8.0, 0.0, 0.0, 0.32],
            "traffic_lights": [("lc_7", False)],
            "driving_command": np.array([0, 1, 0, 0]),
            "cams": cams,
            "lidar_path": f"{LOG}/MergedPointCloud/{token(i)}.pcd",
            "anns": {
                # A vehicle 20 m ahead at the ego's speed, a standing pedestrian 10 m ahead on the right.
                "gt_boxes": np.array([[20.0, 0.4, 0.8, 4.6, 1.9, 1.6, 0.05], [10.0 - 4.0 * 0.5 * i, -6.0, 0.9, 0.6, 0.6, 1.8, 1.57]]),
                "gt_names": np.array(["vehicle", "pedestrian"]),
                "gt_velocity_3d": np.array([[8.0, 0.0, 0.0], [0.0, 0.0, 0.0]]),
                "instance_tokens": ["inst_car", "inst_ped"],
                "track_tokens": ["track_car", "track_ped"],
            },
        }
    )

logs = os.path.join(out, "navsim_logs", SPLIT)
os.makedirs(logs, exist_ok=True)
with open(os.path.join(logs, f"{LOG}.pkl"), "wb") as f:
    pickle.dump(frames, f, protocol=4)

for i in sorted(WITH_IMAGES):
    for k, name in enumerate(["CAM_L0", "CAM_F0", "CAM_R0"]):
        d = os.path.join(out, "sensor_blobs", SPLIT, LOG, name)
        os.makedirs(d, exist_ok=True)
        px = np.zeros((H, W, 3), dtype=np.uint8)
        px[: H // 2] = (90 + 40 * k, 140, 200)  # sky, a shade per camera
        px[H // 2 :] = (70, 70, 70)  # road
        px[H // 2 - 6 : H // 2, 24 + 4 * i : 36 + 4 * i] = (200, 30, 30)  # the vehicle ahead, moving per frame
        Image.fromarray(px).save(os.path.join(d, f"{token(i)}.jpg"), quality=90)
print(f"wrote {logs}/{LOG}.pkl and {3 * len(WITH_IMAGES)} JPEGs")
