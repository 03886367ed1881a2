"""Encoder, denoiser, diffusion schedule and samplers, estimators, heads, baselines, zoo."""
