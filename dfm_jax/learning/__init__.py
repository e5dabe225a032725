"""Motion learning (DFM stage 3): the MJX dance-imitation env, its reference table and brax PPO training.

    from dfm_jax.learning import config, reference, env, train, policy
    table = reference.build_reference_table(clips, config.DanceEnvConfig(), model=rep.load_committed("dfm"))
    env = env.DanceEnv(config.DanceEnvConfig(), table)
"""
