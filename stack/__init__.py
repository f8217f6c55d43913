"""The local stack's glue: the Zenoh router entry point (and, with the gateway issue, the demo runner).

Not one of the three product packages: it imports none of them."""
