"""vehicle_sim: PX4-like simulated quadrotors (physics, rate loop, PX4's MAVLink side, emulated
radio) in their own process. It never imports gateway or mocap: they meet on MAVLink and Zenoh."""
