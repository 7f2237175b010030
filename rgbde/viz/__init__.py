"""Visualisation: images, plots and videos for people. A leaf of the package."""
