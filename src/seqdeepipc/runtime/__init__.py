"""seqdeepipc.runtime."""
