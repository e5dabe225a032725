"""Motion representation (DFM Sec. Method, Eq. 1-3, Table I): the periodic autoencoder with FLD latent dynamics.

    from dfm_jax import representation as rep
    model = rep.load_committed("dfm")
    latents = rep.encode_clip(model, clip.qpos, clip.loop)  # [T, c] fresh encoding at every frame
    q_star = rep.reconstruct(model, latents)  # [T, 14] rad, last frame of each decoded window
"""

from dfm_jax.representation.checkpoint import (MODELS_DIR, committed_dir, committed_name, load_committed, load_model,
                                               load_recorded, model_size_bytes, recorded_dir, save_model,
                                               saved_baseline)
from dfm_jax.representation.encoding import (check_clip, clip_windows, dfm_reconstruct_clip, encode_clip,
                                             fld_reconstruct_clip, propagate, reconstruct, window_indices)
from dfm_jax.representation.pae import (PeriodicAutoencoder, decode, encode, fft_parameters, init_model, time_grid,
                                        wrap_phase)
from dfm_jax.representation.training import TrainResult, make_optimizer, reconstruction_mae, train
from dfm_jax.representation.types import Latents, PAEConfig, PAEModel

__all__ = [
    "Latents", "MODELS_DIR", "PAEConfig", "PAEModel", "PeriodicAutoencoder", "TrainResult", "check_clip",
    "clip_windows", "committed_dir", "committed_name", "decode", "dfm_reconstruct_clip", "encode", "encode_clip",
    "fft_parameters", "fld_reconstruct_clip", "init_model", "load_committed", "load_model", "load_recorded",
    "make_optimizer", "model_size_bytes", "propagate", "reconstruct", "reconstruction_mae", "recorded_dir",
    "save_model", "saved_baseline", "time_grid", "train", "window_indices", "wrap_phase",
]
