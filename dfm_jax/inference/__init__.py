"""Stage 4, inference: latent transitions between dances and (later) the 100 Hz runtime controller."""
