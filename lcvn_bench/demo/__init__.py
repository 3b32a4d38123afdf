"""The procedural demo world: a seeded 2-D world with named landmarks, an egocentric ray-cast camera,
scripted robot routes, and a tree of raw recordings in the five source formats (see docs/demo.md)."""
