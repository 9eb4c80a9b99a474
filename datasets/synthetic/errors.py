"""Errors of the synthetic clip source: each message names the file or setting and the problem."""


class SynthError(ValueError):
    """Base class of every error raised by `mimicam.datasets.synthetic`."""


class BvhError(SynthError):
    """A BVH file that cannot be read or mapped to the 13 keypoints."""


class SynthConfigError(SynthError):
    """A bad synthetic-dataset configuration (unknown style, impossible limits, ...)."""


class TrajectoryError(SynthError):
    """No camera trajectory of a style satisfies the drone limits for this subject motion."""
