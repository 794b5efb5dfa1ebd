"""Scale-out: the same work on a Ray cluster, results back in input order (docs/scale.md)."""
