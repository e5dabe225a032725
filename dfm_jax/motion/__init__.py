"""Motion design (DFM stage 1): the clip type, keyframe authoring, the 34-dance library, import/export."""

import importlib
import types

from dfm_jax import robots
from dfm_jax.motion import authoring, io, library, poses, processing
from dfm_jax.motion.clip import SPEEDS, WINDOW, MotionClip, MotionError, SpeedReport, check_clip, speed_report

# Each robot's built-in library: modules with dance_names, build_clip(name, speed), all_clips and clips_from_labels.
LIBRARIES = {"aibo": "dfm_jax.motion.library", "mit_humanoid": "dfm_jax.motion.humanoid_gaits"}


def library_for(robot: str) -> types.ModuleType:
  """The built-in motion library of `robot` (aibo: the 34 dances; mit_humanoid: the 42 generated gaits)."""
  if robot not in LIBRARIES:
    raise MotionError(f"dfm_jax.motion: field 'robot': found {robot!r}; expected one of {sorted(LIBRARIES)}")
  return importlib.import_module(LIBRARIES[robot])


def figure_dances(robot: str | robots.RobotSpec, field: str) -> tuple[str, ...]:
  """The dances of `figures.<field>` in the robot's robot.json (a dance field of robots.FigureSpec; `robot` a name or
  its spec), each checked against the robot's library; where robot.json leaves the field out, the library's first
  robots.FIGURE_DANCES[field] dances."""
  spec = robot if isinstance(robot, robots.RobotSpec) else robots.load_robot(robot)
  names = library_for(spec.name).dance_names()
  value = getattr(spec.figures, field)
  chosen = ((value,) if isinstance(value, str) else value) if value else names[:robots.FIGURE_DANCES[field]]
  unknown = [n for n in chosen if n not in names]
  if unknown:
    raise robots.RobotSpecError(f"{spec.mjcf.parent / robots.ROBOT_FILE}: field 'figures.{field}': found unknown "
                                f"dances {unknown}; expected dances of the {spec.name} library ({', '.join(names)})")
  return tuple(chosen)


def figure_dance(robot: str | robots.RobotSpec, field: str = "dance") -> str:
  """The one dance of `figure_dances(robot, field)`, for 'dance' and 'speed_dance'."""
  return figure_dances(robot, field)[0]


__all__ = ["LIBRARIES", "MotionClip", "MotionError", "SPEEDS", "WINDOW", "SpeedReport", "authoring", "check_clip",
           "figure_dance", "figure_dances", "io", "library", "library_for", "poses", "processing", "speed_report"]
