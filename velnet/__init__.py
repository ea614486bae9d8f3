"""velnet: how much of a camera's ego-velocity can a CNN read from one still image?"""

__version__ = "0.1.0"
