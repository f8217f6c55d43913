"""What touches the OS: UDP sockets, Zenoh, signals, the wall clock."""
