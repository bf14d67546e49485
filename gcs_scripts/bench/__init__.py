"""``morphquad bench`` and its sections (offline loop, SITL process, Zenoh state bus)."""
