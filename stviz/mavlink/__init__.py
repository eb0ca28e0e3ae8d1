"""The vehicle side: the only package that imports pymavlink.

- ``frames``: NED/FRD <-> ENU/FLU, global <-> local (pure numpy, no pymavlink)
- ``logs``: .tlog, DataFlash .bin and PX4 .ulg flight logs -> scene frames
- ``link``: a read-only live MAVLink link to a vehicle (mirror), with recording
- ``tracking``: the cubic reference anchored at a chosen start, and tracking metrics
- ``publisher``: the simulation sent as a MAVLink 2 vehicle
"""
