"""Stage 4, inference: the 100 Hz runtime, NumPy only (`runtime`, `bundle`, `imu`, `numpy_pae`); importing it loads
no jax, brax, flax or MuJoCo. See README.md in this folder for the example control loop; the tools that need the
training stack (bundle export, latency, the jax latent blend) live in `dfm_jax.experiments`."""
