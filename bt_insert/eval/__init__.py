"""Evaluation harness: matching tables and end-to-end insertion benchmark."""
