"""Shared model parts: schedule, diffusion helpers, embeddings, text encoders, latent codecs."""
