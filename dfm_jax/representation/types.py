"""Types of the motion representation stage: the PAE/FLD config, the latent parameters and the trained model."""

import dataclasses
import json
import math
import numbers
from typing import Any

import flax.struct
import jax

from dfm_jax import robot


@dataclasses.dataclass(frozen=True)
class PAEConfig:
  """Periodic autoencoder (PAE) with FLD latent dynamics.

  Defaults are DFM Table I ("Motion Representation Hyper Parameters") where the table gives a value; the rest follow
  FLD's `scripts/fld/experiment.py` (mit-biomimetics/fld a2b04c5), which DFM says it adheres to.
  """
  # --- DFM Table I.
  dt: float = robot.CTRL_DT  # Δt = 0.01 s, the motion and control step.
  batch_size: int = 50  # "mini batch size 50": 50 windows per iteration (lead's reading of Table I).
  learning_rate: float = 1e-4
  weight_decay: float = 5e-4  # Coupled L2 as FLD's torch.optim.Adam(weight_decay=...); see `make_optimizer`.
  iterations: int = 5000  # "max iterations"; one optimiser step each.
  channels: int = 8  # c, latent channels.
  window: int = 100  # H. Even, so the kernel-H convolutions pad 'SAME' (FLD's (H-1)/2 padding needs odd H).
  forecast_steps: int = 0  # N of Eq. 3: DFM uses 0; the FLD baseline N = 100 at Δt = 0.01 (paper, Sec. Method).
  # --- FLD experiment.py.
  hidden: tuple[int, ...] = (64, 64)  # Encoder widths before the latent conv; the decoder mirrors them.
  noise: float = 0.1  # Gaussian input noise in z-scored units (FLD noise_level), on the encoded window only.
  # --- dfm_jax choices (documented in representation/README.md).
  state_dim: int = robot.NUM_JOINTS  # d = 14 joint positions.
  forecast_sample_steps: int = 0  # 0: exact Eq. 3 over all i = 0..N; K > 0: K random i per step, rescaled.
  seed: int = 0  # Initialisation and data sampling: step s draws from fold_in(key(seed), s).
  val_fraction: float = 0.1  # Last 10 % of window end positions of each clip are held out for validation.
  val_windows: int = 1024  # Fixed held-out windows evaluated every `val_every` steps.
  val_every: int = 500
  checkpoint_every: int = 500

  def __post_init__(self):
    for f in dataclasses.fields(self):  # Types first: an edited config.json may hold "5" or [5] for a number.
      value = getattr(self, f.name)
      allowed = {int: numbers.Integral, float: numbers.Real}.get(f.type)
      if allowed and (isinstance(value, bool) or not isinstance(value, allowed)):
        raise ValueError(f"PAEConfig.{f.name} must be {'a number' if f.type is float else 'an integer'}, "
                         f"got {value!r}")
      if f.type is float and not math.isfinite(value):
        raise ValueError(f"PAEConfig.{f.name} must be finite, got {value!r}")
    positive = ("dt", "batch_size", "learning_rate", "iterations", "channels", "window", "state_dim",
                "val_every", "checkpoint_every", "val_windows")
    for name in positive:
      if not getattr(self, name) > 0:
        raise ValueError(f"PAEConfig.{name} must be > 0, got {getattr(self, name)!r}")
    if self.window < 4:
      raise ValueError(f"PAEConfig.window must be >= 4 frames for a spectrum, got {self.window}")
    if self.window % 2:
      raise ValueError(f"PAEConfig.window must be even (as Table I's H = 100: the encoder's 'SAME' padding and the "
                       f"runtime's NumPy PAE are built and tested for even H), got {self.window}; use "
                       f"{self.window + 1}")
    if not 0 <= self.seed < 2**32:
      raise ValueError(f"PAEConfig.seed must be in [0, 2**32) (a uint32 PRNG seed), got {self.seed}")
    if self.forecast_steps < 0 or self.weight_decay < 0 or self.noise < 0:
      raise ValueError("PAEConfig.forecast_steps, weight_decay and noise must be >= 0, got "
                       f"{self.forecast_steps}, {self.weight_decay}, {self.noise}")
    if not 0 <= self.forecast_sample_steps <= self.forecast_steps + 1:
      raise ValueError(f"PAEConfig.forecast_sample_steps must be in [0, forecast_steps + 1 = "
                       f"{self.forecast_steps + 1}], got {self.forecast_sample_steps}")
    if not 0.0 <= self.val_fraction < 1.0:
      raise ValueError(f"PAEConfig.val_fraction must be in [0, 1), got {self.val_fraction}")
    if not isinstance(self.hidden, tuple) or not all(isinstance(w, int) and w > 0 for w in self.hidden):
      raise ValueError(f"PAEConfig.hidden must be a tuple of positive ints, got {self.hidden!r}")

  def replace(self, **changes) -> "PAEConfig":
    return dataclasses.replace(self, **changes)

  def network_only(self) -> "PAEConfig":
    """This config with every field the network does not read set to its default, so jitted encode/decode
    compile once per architecture, not once per training setting."""
    return PAEConfig(dt=self.dt, channels=self.channels, window=self.window, hidden=self.hidden,
                     state_dim=self.state_dim)

  def to_json(self) -> dict[str, Any]:
    return dataclasses.asdict(self)

  @classmethod
  def from_json(cls, data: dict[str, Any], source: str = "<dict>") -> "PAEConfig":
    """Rebuilds a config saved by `to_json`; `source` names the file in errors."""
    if not isinstance(data, dict):
      raise ValueError(f"{source}: found {type(data).__name__}; expected a JSON object of PAEConfig fields")
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - known)
    if unknown:
      raise ValueError(f"{source}: unknown PAEConfig fields {unknown}; expected a subset of {sorted(known)}")
    data = dict(data)
    if "hidden" in data:
      if not isinstance(data["hidden"], (list, tuple)):
        raise ValueError(f"{source}: field 'hidden': found {data['hidden']!r}; expected a list of positive ints")
      data["hidden"] = tuple(data["hidden"])
    try:
      return cls(**data)
    except (TypeError, ValueError) as e:
      raise ValueError(f"{source}: {e}") from None

  def dumps(self) -> str:
    return json.dumps(self.to_json(), indent=2, sort_keys=True)


@flax.struct.dataclass
class Latents:
  """FLD latent parameters, each [..., c]: phase φ in cycles in [-0.5, 0.5) at the window centre, frequency f in Hz,
  amplitude a and offset b in latent units. θ = (f, a, b)."""
  phase: jax.Array
  frequency: jax.Array
  amplitude: jax.Array
  offset: jax.Array

  def __getitem__(self, index) -> "Latents":
    return jax.tree.map(lambda x: x[index], self)

  @property
  def shape(self) -> tuple[int, ...]:
    return self.phase.shape


@flax.struct.dataclass
class PAEModel:
  """Everything needed to encode and decode: the config, flax variables ({'params', 'batch_stats'}) and the
  per-joint z-score statistics of the training data, state_mean [d] and state_std [d] in rad."""
  config: PAEConfig = flax.struct.field(pytree_node=False)
  variables: Any
  state_mean: jax.Array
  state_std: jax.Array

  def network_only(self) -> "PAEModel":
    """The same model with `config.network_only()` (see there); encodes and decodes identically."""
    return self.replace(config=self.config.network_only())
