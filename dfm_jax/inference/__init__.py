"""Stage 4, inference: latent transitions (`transitions`) and the 100 Hz runtime (`runtime`, `bundle`, `imu`,
`numpy_pae`); see README.md in this folder for the example control loop."""
