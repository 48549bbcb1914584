"""seqdeepipc.data.synthetic."""
