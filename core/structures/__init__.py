"""The search structures, one module per method of the course notes: each a builder
and a bound on top of :class:`SearchStructure`."""
