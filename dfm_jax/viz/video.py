"""Writing frames to disk: animated GIF with Pillow (no extra dependency; matplotlib already needs Pillow)."""

import pathlib

import numpy as np


def check_frames(frames: np.ndarray, name: str = "frames") -> np.ndarray:
  """uint8 [F, H, W, 3] or raises naming the problem."""
  frames = np.asarray(frames)
  if frames.ndim != 4 or frames.shape[-1] != 3 or frames.shape[0] == 0:
    raise ValueError(f"{name}: expected RGB frames [F, H, W, 3] with F >= 1, got shape {frames.shape}")
  if frames.dtype != np.uint8:
    raise ValueError(f"{name}: expected dtype uint8 (0..255), got {frames.dtype}")
  return frames


def write_gif(frames: np.ndarray, path: str | pathlib.Path, fps: float = 25.0, loop: bool = True) -> pathlib.Path:
  """Writes an animated GIF (temp file, then rename). GIF stores delays in 10 ms units, so 25 or 50 fps are exact."""
  from PIL import Image  # pylint: disable=import-outside-toplevel
  frames = check_frames(frames)
  if not fps > 0:
    raise ValueError(f"fps: found {fps}; expected > 0")
  path = pathlib.Path(path)
  if path.suffix.lower() != ".gif":
    raise ValueError(f"{path}: expected a .gif file name")
  path.parent.mkdir(parents=True, exist_ok=True)
  images = [Image.fromarray(f) for f in frames]
  tmp = path.with_name(f".{path.name}.tmp")
  images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:], duration=int(round(1000.0 / fps)),
                 loop=0 if loop else None, optimize=False, disposal=1)
  tmp.replace(path)
  return path


def read_gif(path: str | pathlib.Path) -> tuple[np.ndarray, float]:
  """(frames [F, H, W, 3] uint8, fps) of a GIF; for tests and notebooks that check what was written."""
  from PIL import Image, ImageSequence  # pylint: disable=import-outside-toplevel
  with Image.open(path) as image:
    duration = image.info.get("duration", 40)
    frames = np.stack([np.asarray(f.convert("RGB")) for f in ImageSequence.Iterator(image)])
  return frames, 1000.0 / duration


def show_gif(path: str | pathlib.Path):
  """An IPython display object for a GIF (inline in Jupyter/Colab)."""
  from IPython.display import Image as IPyImage  # pylint: disable=import-outside-toplevel
  return IPyImage(filename=str(path))
