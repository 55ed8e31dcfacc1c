"""Simulated cell: scenes, renderer, contact model, simulated devices."""
