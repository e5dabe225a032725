"""The aibo-like 14-DoF robot: joint order, limits and timing shared by every stage.

Numbers: ERS-7 joint ranges and Sony-recommended servo speeds (Tekkotsu `Shared/ERS7Info.h`), ERS-1000 total
mass 2.2 kg; see `robots/aibo/README.md` for each number's source or 'estimate'. The MJCF in `robots/aibo/`
must agree with this file (tests/test_robot.py checks it).

Sign conventions (x forward, y left, z up; all legs share them, so a left/right mirror keeps the numbers):
- `*_hip_pitch` (ERS-7 "rotator"): positive swings the paw forward.
- `*_hip_roll` (ERS-7 "elevator"): positive abducts the leg, paw away from the body.
- `*_knee`: positive flexes; front knees point backward (paw moves forward when flexing), hind knees point
  forward (paw moves backward when flexing).
- `head_pitch`: positive lifts the nose. `head_yaw`: positive turns the head to the robot's left.
"""

import os
import pathlib

import numpy as np

LEGS = ("FL", "FR", "RL", "RR")
LEG_JOINTS = ("hip_pitch", "hip_roll", "knee")  # aibo's chain order: pitch, then roll, then knee.
JOINT_NAMES = tuple(f"{leg}_{j}" for leg in LEGS for j in LEG_JOINTS) + ("head_pitch", "head_yaw")
NUM_JOINTS = len(JOINT_NAMES)  # 14
HEAD_JOINTS = ("head_pitch", "head_yaw")
FEET = tuple(f"{leg}_foot" for leg in LEGS)

_DEG = np.pi / 180.0
# Joint ranges in degrees (ERS7Info.h): rotator front -115..130, hind -130..115; elevator -10..88;
# knee -25..122; neck tilt -75..0 and nod -15..45 merged into one head pitch (-75..45, estimate); pan -88..88.
_RANGE_DEG = {
    "F_hip_pitch": (-115.0, 130.0),
    "R_hip_pitch": (-130.0, 115.0),
    "hip_roll": (-10.0, 88.0),
    "knee": (-25.0, 122.0),
    "head_pitch": (-75.0, 45.0),
    "head_yaw": (-88.0, 88.0),
}
# Servo speed limits in rad/s (ERS7Info.h, labelled rad/ms there but only rad/s makes sense): rotator 4.87,
# elevator 5.28, knee 5.28, neck tilt 3.19 (used for head pitch), pan 10.06.
_SPEED = {"hip_pitch": 4.87, "hip_roll": 5.28, "knee": 5.28, "head_pitch": 3.19, "head_yaw": 10.06}


def _joint_range(name: str) -> tuple[float, float]:
  if name.endswith("hip_pitch"):
    key = name[0] + "_hip_pitch"
  else:
    key = name.split("_", 1)[1] if name[:2] in LEGS else name
  lo, hi = _RANGE_DEG[key]
  return lo * _DEG, hi * _DEG


def _joint_speed(name: str) -> float:
  return _SPEED[name.split("_", 1)[1] if name[:2] in LEGS else name]


JOINT_LOWER = np.array([_joint_range(n)[0] for n in JOINT_NAMES])
JOINT_UPPER = np.array([_joint_range(n)[1] for n in JOINT_NAMES])
JOINT_SPEED_LIMIT = np.array([_joint_speed(n) for n in JOINT_NAMES])

# Standing pose (estimate): thighs tilted 0.5 rad towards the body centre, knees flexed 1.0 rad, so each paw sits
# under its hip; head level.
HOME_QPOS = np.array([-0.5, 0.0, 1.0] * 2 + [0.5, 0.0, 1.0] * 2 + [0.0, 0.0])

# Timing (DFM paper, Motion Learning): physics 400 Hz, control 100 Hz; motion data at 100 Hz.
SIM_DT = 0.0025
CTRL_DT = 0.01
N_SUBSTEPS = 4
MOTION_FPS = 100.0

# Left/right mirror: permutation of joint indices and sign per joint (only head yaw flips).
MIRROR_PERMUTATION = np.array(
    [JOINT_NAMES.index({"L": n.replace("L_", "R_", 1), "R": n.replace("R_", "L_", 1)}.get(n[1], n))
     if n[:2] in LEGS else JOINT_NAMES.index(n) for n in JOINT_NAMES])
MIRROR_SIGN = np.array([-1.0 if n == "head_yaw" else 1.0 for n in JOINT_NAMES])

ROBOTS_DIR = pathlib.Path(os.environ.get("DFM_ROBOTS_DIR", pathlib.Path(__file__).resolve().parents[1] / "robots"))
AIBO_XML = ROBOTS_DIR / "aibo" / "aibo.xml"
SCENE_XML = ROBOTS_DIR / "aibo" / "scene.xml"
