"""Exports a trained PAE and a trained policy as one controller bundle for the NumPy runtime (inference/bundle.py).

    python -m dfm_jax.experiments.export_bundle --out dfm_jax/inference/controllers/dfm_dance.npz
    python -m dfm_jax.experiments.export_bundle --robot mit_humanoid   # controllers/mit_humanoid/dfm_dance.npz

The bundle records its robot (--robot, default aibo): its joints, limits and home pose and every dance of its
library; the PAE and policy default to the robot's committed dfm ones, and a --policy or --pae of another robot is
refused before anything is written.
"""

import argparse
import pathlib
import sys
from typing import Optional

from brax.training.agents.ppo import checkpoint as ppo_checkpoint

from dfm_jax import atomic, motion, readers, robots
from dfm_jax.experiments import pieces as pieces_lib
from dfm_jax.inference.bundle import NumpyPolicy, committed_bundle, dance_tracks, make_bundle, save_bundle
from dfm_jax.inference.numpy_pae import NumpyPAE
from dfm_jax.learning import policy as policy_lib


def export_committed(out: pathlib.Path, pae_dir: Optional[pathlib.Path] = None,
                     policy_dir: Optional[pathlib.Path] = None, robot: str = robots.DEFAULT_ROBOT) -> pathlib.Path:
  """Bundles a policy folder (default: the robot's committed DFM one) and the PAE it was trained with (or `pae_dir`,
  refused if its latents do not fit the policy)."""
  model, inference, env_config, source = pieces_lib.policy_and_pae(policy_dir, pae_dir, robot)
  policy_dir = pathlib.Path(policy_dir or policy_lib.committed_dir(robot) / "dfm")
  meta = readers.read_json(policy_dir / policy_lib.META_FILE)  # checked by the load above
  config = ppo_checkpoint.load_config(policy_dir)  # brax appends ppo_network_config.json
  policy = NumpyPolicy.from_brax_params(inference.params, bool(config.normalize_observations))
  bundle = make_bundle(NumpyPAE.from_model(model), policy, env_config, dance_tracks(robot_name=env_config.robot),
                       {"pae": _source(pathlib.Path(source)), "policy": _source(policy_dir),
                        "policy_meta": meta})
  return save_bundle(bundle, out)


def _source(path: pathlib.Path) -> str:
  """`path` relative to the checkout where it lies inside it, so a committed bundle names no machine's folders."""
  path = pathlib.Path(path).resolve()
  root = pathlib.Path(__file__).resolve().parents[2]
  return str(path.relative_to(root)) if path.is_relative_to(root) else str(path)


def main(argv=None) -> int:
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--robot", default=robots.DEFAULT_ROBOT, choices=sorted(motion.LIBRARIES),
                      help="robots/<name>/: the robot the bundle is for, its committed PAE and policy")
  parser.add_argument("--out", type=atomic.output_file, default=None,
                      help="bundle file (default: the robot's committed one under dfm_jax/inference/controllers/)")
  parser.add_argument("--pae", type=pathlib.Path, default=None,
                      help="PAE model folder (default: the one the --policy was trained with, as its metadata records)")
  parser.add_argument("--policy", type=pathlib.Path, default=None,
                      help="policy folder (default: the robot's committed dfm)")
  args = parser.parse_args(argv)
  problem = pieces_lib.robot_mismatch(args.robot, args.policy, args.pae)
  if problem:
    parser.error(problem)
  try:
    path = export_committed(args.out or committed_bundle(args.robot), args.pae, args.policy, args.robot)
  except (FileNotFoundError, ValueError) as e:  # ValueError: a damaged file (FileFormatError) or a mismatch of pieces.
    print(f"error: {e}", file=sys.stderr)
    return 2
  print(f"wrote {path} (robot {args.robot})")
  return 0


if __name__ == "__main__":
  sys.exit(main())
