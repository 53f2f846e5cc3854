"""DDPGwB agent: networks and losses."""
