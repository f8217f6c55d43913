"""The gateway: motion-capture poses in over Zenoh, MPC + Σ, rate and thrust setpoints out over
MAVLink. ``gateway.control`` is the pure control core; ``gateway.core`` joins ingest, estimator,
supervisor, controller and MAVLink session for one vehicle; ``gateway.io`` is the daemon around it."""
