"""Hole perception: segmentation, localisation, yaw canonicalisation and views."""
