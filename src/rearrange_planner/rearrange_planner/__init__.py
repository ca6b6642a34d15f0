"""Rearrange objects to match a goal scene by latent matching and pick-and-place."""
