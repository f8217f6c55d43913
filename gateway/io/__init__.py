"""What touches the OS for the gateway: the UDP socket, Zenoh, signals, the flight-log file."""
