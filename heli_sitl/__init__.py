"""heli-sitl: software-in-the-loop simulation of the HeLion miniature helicopter."""

__version__ = "0.1.0"
