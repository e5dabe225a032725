"""Motion design (DFM stage 1): the clip type, keyframe authoring, the 34-dance library, import/export."""

from dfm_jax.motion import authoring, io, library, poses, processing
from dfm_jax.motion.clip import SPEEDS, WINDOW, MotionClip, MotionError, SpeedReport, check_clip, speed_report

__all__ = ["MotionClip", "MotionError", "SPEEDS", "WINDOW", "SpeedReport", "authoring", "check_clip", "io",
           "library", "poses", "processing", "speed_report"]
