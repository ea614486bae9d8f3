"""Baselines that are not the CNN: classical blur estimation from one image, two-frame optical flow."""
