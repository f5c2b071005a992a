"""Plots, widgets and Meshcat views. Import the submodule you need (nothing heavy is imported here)."""
