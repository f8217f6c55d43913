"""The simulated vehicle's autopilot: an autopilot-neutral MAVLink endpoint and its personalities.

``endpoint`` holds what every MAVLink autopilot does alike (links, signing, streams, parameters);
``px4`` is PX4's commander and wire behaviour; ``telemetry`` encodes the shared messages;
``demand`` is the contract with the simulator's onboard controllers.
"""
