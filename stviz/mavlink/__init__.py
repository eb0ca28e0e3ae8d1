"""The Pixhawk side: the only package that imports pymavlink.

`stviz.mavlink.frames` converts MAVLink's NED / body-FRD conventions to the scene's ENU / FLU
(pure numpy, no pymavlink); `stviz.mavlink.logs` reads .tlog, DataFlash .bin and PX4 .ulg logs.
"""
