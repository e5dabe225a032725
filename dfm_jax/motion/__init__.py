"""Motion design (DFM stage 1): the clip type, keyframe authoring, the 34-dance library, import/export."""

import importlib
import types

from dfm_jax.motion import authoring, io, library, poses, processing
from dfm_jax.motion.clip import SPEEDS, WINDOW, MotionClip, MotionError, SpeedReport, check_clip, speed_report

# Each robot's built-in library: modules with dance_names, build_clip(name, speed), all_clips and clips_from_labels.
LIBRARIES = {"aibo": "dfm_jax.motion.library", "mit_humanoid": "dfm_jax.motion.humanoid_gaits"}


def library_for(robot: str) -> types.ModuleType:
  """The built-in motion library of `robot` (aibo: the 34 dances; mit_humanoid: the 42 generated gaits)."""
  if robot not in LIBRARIES:
    raise MotionError(f"dfm_jax.motion: field 'robot': found {robot!r}; expected one of {sorted(LIBRARIES)}")
  return importlib.import_module(LIBRARIES[robot])


__all__ = ["LIBRARIES", "MotionClip", "MotionError", "SPEEDS", "WINDOW", "SpeedReport", "authoring", "check_clip",
           "io", "library", "library_for", "poses", "processing", "speed_report"]
