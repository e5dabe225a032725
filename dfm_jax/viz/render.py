"""Headless rendering of a robot's trajectories with `mujoco.Renderer`: a simulated rollout next to the reference pose
played kinematically (qpos set, mj_forward, no physics), or a reference clip alone.

Trajectories are full MuJoCo qpos [T, 7 + J] (trunk position 3, quaternion 4, the J joints in the robot's
`joint_names` order; aibo: J = 14) at the control rate (100 Hz); joint-only references [T, J] get the trunk of the
scene's `home` keyframe, i.e. the trunk is held at its standing height. Frames are uint8 RGB [F, H, W, 3], subsampled
to the video frame rate. `robot_name` names the robot (`robots/<name>/`, default aibo).
"""

import dataclasses
import functools
from collections.abc import Sequence

import numpy as np

from dfm_jax import robot, robots
from dfm_jax.viz import gl

gl.select_backend()
import mujoco  # noqa: E402  (after select_backend, which must run before the first mujoco import)

ROOT_SIZE = 7  # free joint: position 3 + quaternion 4.
GHOST_RGBA = (0.95, 0.45, 0.15, 0.35)  # translucent orange: the reference drawn over the simulated robot.


@dataclasses.dataclass(frozen=True)
class Camera:
  """A free camera; defaults are scene.xml's <visual><global> view and <statistic center>."""
  distance: float = 0.75  # m
  azimuth: float = 150.0  # deg
  elevation: float = -20.0  # deg
  lookat_height: float = 0.1  # m, scene.xml statistic centre z.
  track: bool = True  # Follow the trunk in x and y (a dancing robot drifts a little).


# Per robot, a view that frames it whole (the aibo's is its scene.xml view; the humanoid stands about 1 m tall).
CAMERAS = {"aibo": Camera(), "mit_humanoid": Camera(distance=2.4, azimuth=150.0, elevation=-12.0, lookat_height=0.55)}


def default_camera(robot_name: str = robots.DEFAULT_ROBOT) -> Camera:
  return CAMERAS.get(robot_name, Camera())


def home_root(robot_name: str = robots.DEFAULT_ROBOT) -> np.ndarray:
  """[7] trunk position and quaternion of the scene's 'home' keyframe (standing height, level)."""
  return _home_root(robot_name).copy()


@functools.lru_cache(maxsize=None)
def _home_root(robot_name: str) -> np.ndarray:
  # Parsing the scene takes tens of ms; every render of joint angles needs its root, and the scene never changes.
  scene = robots.load_robot(robot_name).scene
  model = mujoco.MjModel.from_xml_path(str(scene))
  key = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "home")
  if key < 0:
    raise ValueError(f"{scene}: no keyframe named 'home'; expected the standing pose")
  return np.array(model.key_qpos[key][:ROOT_SIZE])


def full_qpos(qpos: np.ndarray, name: str = "qpos", robot_name: str = robots.DEFAULT_ROBOT) -> np.ndarray:
  """[T, 7 + J] from [T, 7 + J] (returned as is) or joint angles [T, J] (trunk held at the home keyframe)."""
  qpos = np.asarray(qpos, np.float64)
  joints = robots.load_robot(robot_name).num_joints
  if qpos.ndim != 2 or qpos.shape[1] not in (joints, ROOT_SIZE + joints):
    raise ValueError(f"{name}: expected [T, {ROOT_SIZE + joints}] full qpos or [T, {joints}] joint angles in "
                     f"{robot_name}'s joint_names order, got shape {qpos.shape}")
  if not np.isfinite(qpos).all():
    bad = np.flatnonzero(~np.isfinite(qpos).all(axis=1))
    raise ValueError(f"{name}: {bad.size} frames hold NaN/inf (first at frame {bad[0]}); expected finite values")
  if qpos.shape[1] == ROOT_SIZE + joints:
    return qpos
  root = np.broadcast_to(home_root(robot_name), (qpos.shape[0], ROOT_SIZE))
  return np.concatenate([root, qpos], axis=1)


def frame_indices(num_steps: int, source_fps: float, fps: float) -> np.ndarray:
  """Indices of the trajectory steps shown at `fps` video frames per second (nearest step, no repeats)."""
  if not 0 < fps <= source_fps:
    raise ValueError(f"fps: found {fps}; expected 0 < fps <= source_fps = {source_fps}")
  idx = np.round(np.arange(0.0, num_steps, source_fps / fps)).astype(int)
  return np.unique(np.clip(idx, 0, num_steps - 1))


class SceneRenderer:
  """One robot's scene and one offscreen renderer; use as a context manager (OSMesa complains at exit otherwise)."""

  def __init__(self, width: int = 320, height: int = 240, camera: Camera | None = None, effects: bool | None = None,
               robot_name: str = robots.DEFAULT_ROBOT):
    """`effects`: shadows and floor reflection; None turns them on with EGL and off with OSMesa, where they cost
    ~3x per frame (320x240: ~30 ms plain vs ~90 ms, measured on the 2-core CPU machine). `camera` None: the robot's
    default view."""
    self.backend = gl.ensure_headless()
    self.spec = robots.load_robot(robot_name)
    self.model = mujoco.MjModel.from_xml_path(str(self.spec.scene))
    self.model.vis.global_.offwidth = max(self.model.vis.global_.offwidth, width)
    self.model.vis.global_.offheight = max(self.model.vis.global_.offheight, height)
    self._joint_adr = self._joint_addresses()
    self.data = mujoco.MjData(self.model)
    self.ghost = mujoco.MjData(self.model)
    self.camera = default_camera(robot_name) if camera is None else camera
    self._cam = mujoco.MjvCamera()
    mujoco.mjv_defaultFreeCamera(self.model, self._cam)
    self._option = mujoco.MjvOption()
    self._perturb = mujoco.MjvPerturb()
    self._renderer = mujoco.Renderer(self.model, height=height, width=width)
    effects = self.backend == "egl" if effects is None else effects
    for flag in (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION):
      self._renderer.scene.flags[flag] = effects

  def _joint_addresses(self) -> np.ndarray:
    adr, scene, joints = [], self.spec.scene, self.spec.num_joints
    for name in self.spec.joint_names:
      j = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, name)
      if j < 0:
        raise ValueError(f"{scene}: no joint named '{name}'; expected the joint_names of its robot.json")
      adr.append(self.model.jnt_qposadr[j])
    if adr != list(range(ROOT_SIZE, ROOT_SIZE + joints)):
      raise ValueError(f"{scene}: joint qpos addresses {adr}; expected {ROOT_SIZE}..{ROOT_SIZE + joints - 1} in "
                       "joint_names order")
    return np.array(adr)

  def close(self) -> None:
    if self._renderer is not None:
      self._renderer.close()
      self._renderer = None

  def __enter__(self) -> "SceneRenderer":
    return self

  def __exit__(self, *exc) -> None:
    self.close()

  def _pose(self, data: mujoco.MjData, qpos: np.ndarray) -> None:
    data.qpos[:] = qpos
    data.qvel[:] = 0.0
    mujoco.mj_forward(self.model, data)

  def _aim(self, trunk_xy: np.ndarray) -> None:
    c = self.camera
    self._cam.distance, self._cam.azimuth, self._cam.elevation = c.distance, c.azimuth, c.elevation
    xy = trunk_xy if c.track else np.zeros(2)
    self._cam.lookat[:] = (xy[0], xy[1], c.lookat_height)

  def render(self, qpos: np.ndarray, ghost_qpos: np.ndarray | None = None) -> np.ndarray:
    """[H, W, 3] uint8 of the robot at full qpos [7 + J]; `ghost_qpos` [7 + J] is drawn translucent in the same
    scene."""
    if self._renderer is None:
      raise RuntimeError("SceneRenderer.render: the renderer is closed")
    self._pose(self.data, qpos)
    self._aim(self.data.qpos[:2])
    self._renderer.update_scene(self.data, self._cam, self._option)
    if ghost_qpos is not None:
      self._pose(self.ghost, ghost_qpos)
      scene = self._renderer.scene
      first = scene.ngeom
      mujoco.mjv_addGeoms(self.model, self.ghost, self._option, self._perturb, mujoco.mjtCatBit.mjCAT_DYNAMIC,
                          scene)
      for i in range(first, scene.ngeom):
        scene.geoms[i].rgba[:] = GHOST_RGBA
    return self._renderer.render().copy()


def _label(frame: np.ndarray, text: str) -> np.ndarray:
  """Writes `text` in the top-left corner (Pillow's default bitmap font)."""
  from PIL import Image, ImageDraw  # pylint: disable=import-outside-toplevel
  image = Image.fromarray(frame)
  draw = ImageDraw.Draw(image)
  draw.rectangle((0, 0, 7 * len(text) + 6, 14), fill=(0, 0, 0))
  draw.text((3, 1), text, fill=(255, 255, 255))
  return np.asarray(image)


def render_rollout(qpos_traj: np.ndarray, reference_qpos: np.ndarray | None = None, fps: float = 25.0,
                   size: tuple[int, int] = (320, 240), source_fps: float = robot.MOTION_FPS,
                   camera: Camera | None = None, layout: str = "side_by_side",
                   labels: Sequence[str] | None = ("policy", "reference"), effects: bool | None = None,
                   robot_name: str = robots.DEFAULT_ROBOT) -> np.ndarray:
  """Video frames [F, H, W', 3] uint8 of a trajectory, optionally beside its reference.

  Args:
    qpos_traj: [T, 7 + J] full qpos (a simulated rollout) or [T, J] joint angles (played with the trunk at home).
    reference_qpos: None, or [T, J] / [T, 7 + J] reference played kinematically.
    fps: video frame rate; steps are subsampled from `source_fps` (the 100 Hz control rate).
    size: (width, height) of one panel.
    layout: 'side_by_side' (two panels, W' = 2W, each camera follows its robot) or 'overlay' (one panel, the
      reference drawn as a translucent orange ghost with the simulated trunk's pose, so only joints differ).
    labels: panel captions (policy, reference); None for none. A time stamp is added to the first.
    effects: shadows and reflections (see `SceneRenderer`).
    camera: None for the robot's default view (`CAMERAS`).
    robot_name: the robot (`robots/<name>/`) whose scene is drawn.
  """
  if layout not in ("side_by_side", "overlay"):
    raise ValueError(f"layout: found {layout!r}; expected 'side_by_side' or 'overlay'")
  traj = full_qpos(qpos_traj, "qpos_traj", robot_name)
  ref = None if reference_qpos is None else full_qpos(reference_qpos, "reference_qpos", robot_name)
  if ref is not None and ref.shape[0] != traj.shape[0]:
    raise ValueError(f"reference_qpos: {ref.shape[0]} steps; expected as many as qpos_traj ({traj.shape[0]})")
  width, height = size
  frames = []
  with SceneRenderer(width, height, camera, effects, robot_name) as scene:
    for t in frame_indices(traj.shape[0], source_fps, fps):
      if ref is not None and layout == "overlay":
        ghost = np.concatenate([traj[t, :ROOT_SIZE], ref[t, ROOT_SIZE:]])
        panels = [scene.render(traj[t], ghost_qpos=ghost)]
      else:
        panels = [scene.render(traj[t])] + ([scene.render(ref[t])] if ref is not None else [])
      if labels:
        names = [f"{labels[0]} + {labels[1]} (ghost)"] if len(panels) == 1 and ref is not None else list(labels)
        panels = [_label(p, f"{n}  t={t / source_fps:.2f}s" if k == 0 else n)
                  for k, (p, n) in enumerate(zip(panels, names))]
      frames.append(np.concatenate(panels, axis=1))
  return np.stack(frames)


def render_clip(clip, fps: float = 25.0, size: tuple[int, int] = (320, 240), duration_s: float | None = None,
                camera: Camera | None = None, label: str | None = "", effects: bool | None = None) -> np.ndarray:
  """Frames of a MotionClip (or anything with qpos [T, J] and fps) played kinematically, trunk at home height, on the
  clip's robot (`clip.robot`; aibo for anything without one).

  This needs no policy and no physics: it is what a designer looks at first. `label` '' captions the clip name.
  """
  qpos = np.asarray(clip.qpos)
  if duration_s is not None:
    qpos = qpos[:max(1, int(round(duration_s * clip.fps)))]
  caption = getattr(clip, "name", "reference") if label == "" else label
  robot_name = getattr(getattr(clip, "robot", None), "name", robots.DEFAULT_ROBOT)
  return render_rollout(qpos, None, fps=fps, size=size, source_fps=clip.fps, camera=camera,
                        labels=(caption,) if caption else None, effects=effects, robot_name=robot_name)
