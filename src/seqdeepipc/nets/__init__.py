"""seqdeepipc.nets."""
