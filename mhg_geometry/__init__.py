"""Rotation and frame maths, once, for every process (pure: numpy and math only).

gateway, mocap and vehicle_sim each import this package; they still meet only on the wire.
Shared maths is not shared state: nothing here keeps any.
"""
