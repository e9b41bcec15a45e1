"""robocal: kinematic calibration and error compensation for industrial robots."""

from .numerics import pin_kernels as _pin_kernels

_pin_kernels()  # before NumPy and PyTorch load: the same numbers on any x86-64 machine (robocal.numerics)

__version__ = "0.1.0"
