"""The local stack's glue: the Zenoh router entry point and the demo runner (``make demo``).

Not one of the three product packages: it imports none of them and starts them as processes."""
