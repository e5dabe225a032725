"""Exports a trained PAE and a trained policy as one controller bundle for the NumPy runtime (inference/bundle.py).

    python -m dfm_jax.experiments.export_bundle --out dfm_jax/inference/controllers/dfm_dance.npz
"""

import argparse
import pathlib
import sys
from typing import Optional

from brax.training.agents.ppo import checkpoint as ppo_checkpoint

from dfm_jax import readers
from dfm_jax import representation as rep
from dfm_jax.inference.bundle import COMMITTED_BUNDLE, NumpyPolicy, dance_tracks, make_bundle, save_bundle
from dfm_jax.inference.numpy_pae import NumpyPAE
from dfm_jax.learning import policy as policy_lib


def export_committed(out: pathlib.Path, pae_dir: Optional[pathlib.Path] = None,
                     policy_dir: Optional[pathlib.Path] = None) -> pathlib.Path:
  """Bundles a trained PAE model folder and a policy folder (defaults: the committed ones)."""
  model = rep.load_model(pae_dir) if pae_dir else rep.load_committed("dfm")
  policy_dir = pathlib.Path(policy_dir or policy_lib.POLICIES_DIR / "dfm")
  if not (policy_dir / policy_lib.META_FILE).exists():
    raise FileNotFoundError(f"{policy_dir}: no trained policy folder (missing {policy_lib.META_FILE}); create it "
                            "with: python -m dfm_jax.experiments.train_dance --out runs/train-dance, then copy "
                            f"runs/train-dance/policy to {policy_dir}")
  _, env_config, meta = policy_lib.load_policy(policy_dir)
  config = ppo_checkpoint.load_config(policy_dir)  # brax appends ppo_network_config.json
  params = ppo_checkpoint.load(pathlib.Path(policy_dir).resolve())  # orbax needs absolute paths.
  policy = NumpyPolicy.from_brax_params(params, bool(config.normalize_observations))
  bundle = make_bundle(NumpyPAE.from_model(model), policy, env_config, dance_tracks(),
                       {"pae": _source(pae_dir or rep.MODELS_DIR / "dfm"), "policy": _source(policy_dir),
                        "policy_meta": meta})
  return save_bundle(bundle, out)


def _source(path: pathlib.Path) -> str:
  """`path` relative to the checkout where it lies inside it, so a committed bundle names no machine's folders."""
  path = pathlib.Path(path).resolve()
  root = pathlib.Path(__file__).resolve().parents[2]
  return str(path.relative_to(root)) if path.is_relative_to(root) else str(path)


def main(argv=None) -> int:
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--out", type=pathlib.Path, default=COMMITTED_BUNDLE)
  parser.add_argument("--pae", type=pathlib.Path, default=None, help="PAE model folder (default: committed dfm)")
  parser.add_argument("--policy", type=pathlib.Path, default=None, help="policy folder (default: committed dfm)")
  args = parser.parse_args(argv)
  try:
    path = export_committed(args.out, args.pae, args.policy)
  except (FileNotFoundError, readers.FileFormatError) as e:
    print(f"error: {e}", file=sys.stderr)
    return 2
  print(f"wrote {path}")
  return 0


if __name__ == "__main__":
  sys.exit(main())
