"""Odometry, rigid frames, the persistent local rock map, zones and the map store."""
