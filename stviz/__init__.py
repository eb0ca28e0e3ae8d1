"""stviz: a live laboratory for quadrotor trajectory tracking with super-twisting control.

The core (model, reference, disturbance, control, analysis, sim, presets) is
pure: it imports neither viser nor pymavlink.
"""

__version__ = "0.1.0"
