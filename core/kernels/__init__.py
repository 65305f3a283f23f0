"""Per-item arithmetic the structures are made of: exact closest points on triangles
and their frames, bounding spheres, principal frames (covariance), float32 boxes,
Morton codes and the small vector helpers they share."""
