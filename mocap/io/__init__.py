"""What touches the OS: Zenoh sessions, the asyncio composition root, the SDK worker process."""
