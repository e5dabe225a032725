"""Pose vocabulary for authoring aibo dances: partial {joint: degrees} offsets from `robot.HOME_QPOS`.

Geometry behind the helpers (robot.py sign conventions; thigh and shank of about equal length): at home each
knee is flexed by k and each thigh tilted by k/2, so the paw sits under its hip. Flexing a knee by d while
tilting the thigh by d/2 keeps the paw under the hip and shortens the leg; on the ground that lowers the body,
in the air (the other three legs standing) it lifts the paw straight up. Rolling (abducting) the legs on one
side pushes the body towards the other side.
"""

from dfm_jax.motion.authoring import combine

FRONT = ("FL", "FR")
REAR = ("RL", "RR")
LEFT = ("FL", "RL")
RIGHT = ("FR", "RR")
ALL = FRONT + REAR
HOME: dict[str, float] = {}


def _pitch_sign(leg: str) -> float:
  # Shortening a front leg tilts its thigh backwards (negative pitch); a hind leg forwards (positive).
  return -1.0 if leg[0] == "F" else 1.0


def crouch(legs, d: float) -> dict[str, float]:
  """Shortens `legs` by flexing the knees d degrees, paws kept under the hips (d < 0: stand taller)."""
  out = {}
  for leg in legs:
    out[f"{leg}_knee"] = d
    out[f"{leg}_hip_pitch"] = _pitch_sign(leg) * d / 2
  return out


def lean(side: str, d: float) -> dict[str, float]:
  """Shifts the body d degrees of hip roll towards side 'L' or 'R' (the far legs abduct, the near ones adduct)."""
  far, near = (RIGHT, LEFT) if side == "L" else (LEFT, RIGHT)
  return combine({f"{leg}_hip_roll": d for leg in far}, {f"{leg}_hip_roll": -min(d / 2, 8.0) for leg in near})


def rock(d: float) -> dict[str, float]:
  """Moves the body forward (d > 0) or back over planted paws by swinging every thigh by -d degrees."""
  return {f"{leg}_hip_pitch": -d for leg in ALL}


def head(pitch: float = 0.0, yaw: float = 0.0) -> dict[str, float]:
  """Head offset: positive pitch lifts the nose, positive yaw looks to the robot's left."""
  return {"head_pitch": pitch, "head_yaw": yaw}


def unload(leg: str, d: float = 6.0) -> dict[str, float]:
  """Weight shift away from `leg` (sideways and along the body) so the other three can carry the robot."""
  side = "R" if leg[1] == "L" else "L"
  return combine(lean(side, d), rock(d / 2 if leg[0] == "R" else -d / 2))


def lift(leg: str, d: float = 40.0, shift: float = 6.0) -> dict[str, float]:
  """Raises one paw straight up (knee flexed d degrees) with the weight shifted off it."""
  return combine(crouch((leg,), d), unload(leg, shift))


def raise_paw(leg: str, d: float = 60.0, shift: float = 6.0) -> dict[str, float]:
  """A front paw reaching forward and up (hand-shake / wave pose), weight shifted off it."""
  return combine({f"{leg}_hip_pitch": d, f"{leg}_knee": -d / 4}, unload(leg, shift))


def kick(leg: str, d: float = 55.0, shift: float = 6.0) -> dict[str, float]:
  """A hind paw kicked back and up behind the body, weight shifted off it."""
  return combine({f"{leg}_hip_pitch": -d, f"{leg}_knee": -d / 2}, unload(leg, shift))


def bow(d: float = 30.0) -> dict[str, float]:
  """Play bow: chest lowered on the forelegs, rear standing a little taller, nose down."""
  return combine(crouch(FRONT, d), crouch(REAR, -d / 3), head(pitch=-d / 2))
