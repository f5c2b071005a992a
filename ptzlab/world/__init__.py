"""The 2D room world."""
