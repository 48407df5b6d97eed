"""Guidance: convex hulls of the safe path's segments, the point-in-hull safety check, path following."""
