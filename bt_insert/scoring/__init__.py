"""Peg-hole matching and yaw ranking: scorers and the ranking rule."""
