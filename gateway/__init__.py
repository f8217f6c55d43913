"""The gateway: motion-capture poses in over Zenoh, MPC + Σ, rate and thrust setpoints out over
MAVLink. This release holds the control core (gateway.control) and the vehicle presets loader;
the daemon arrives with the gateway issue."""
