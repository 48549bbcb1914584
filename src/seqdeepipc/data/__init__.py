"""seqdeepipc.data."""
