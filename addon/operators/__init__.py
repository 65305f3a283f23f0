"""The tools (build, snap, cursor and origins, measure, align), their options and what
they share."""
