"""DFM locomotion curriculum while dancing: encode -> imitate (imitation reward 0.9) -> locomotion -> evaluation.

    python -m dfm_jax.experiments.locomotion --out runs/locomotion                  # GPU: paper scale; CPU: a small config
    python -m dfm_jax.experiments.locomotion --out runs/locomotion --from-policy dfm_jax/learning/policies/dfm
    python -m dfm_jax.experiments.locomotion --out runs/locomotion_eval --eval-only  # the committed locomotion policy

See `dfm_jax.experiments.curriculum` for the stages, resume and run folder, `task_eval` for the metrics.
"""

import sys

from dfm_jax.experiments import curriculum

if __name__ == "__main__":
  sys.exit(curriculum.main("locomotion"))
