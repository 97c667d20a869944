"""cml: robotic garment perception and manipulation."""

__version__ = "0.1.0"
