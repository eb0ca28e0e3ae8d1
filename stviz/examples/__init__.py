"""Two plug-in controllers written against the documented interface (README, Your own controller).

They are not registered by default: load them as anyone's file, e.g.
``stviz run --controller-file stviz/examples/lqr.py --controller lqr,pid,super-twisting``.
"""
