"""The algorithms (one module each, named in `registry`), their networks and losses."""
