"""Starting vehicles: the one SITL spawner, ``morphquad swarm`` and the Zenoh router."""
