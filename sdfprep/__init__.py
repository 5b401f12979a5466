"""sdfprep: pose-aligned signed-distance training data for hand-object reconstruction."""
__version__ = "0.1.0"
