"""mocap: publishes rigid-body poses on Zenoh (a simulated VICON-like source and bridges to real
systems). Not built yet: this package exists so the layout of DESIGN.md holds from day one; it
must never import gateway or vehicle_sim."""
