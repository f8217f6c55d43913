"""netfault: a UDP impairment proxy to put between a MAVLink vehicle and the gateway (loss, bursts,
delay, jitter, reordering, duplication, blackouts), controlled live over a JSON socket."""
