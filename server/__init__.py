"""graspd: uncalibrated active-stereo reach-and-grasp daemon."""

__version__ = "0.1.0"
