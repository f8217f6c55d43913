"""vehicle_sim: the PX4-like simulated quadrotor process (physics, rate loop, MAVLink endpoint,
link emulation). Not built yet: this package exists so the layout of DESIGN.md holds from day one;
it must never import gateway or mocap."""
