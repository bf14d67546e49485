"""The ground side's links to a vehicle: MAVLink (pymavlink connection, tlog), the Zenoh client
session, and free ports on loopback."""

import os

# pymavlink speaks MAVLink 1 unless told before it is imported (mavlink-interop.md §1.1); every
# module of this package imports pymavlink after this.
os.environ.setdefault("MAVLINK20", "1")

#: The identity ground stations use on MAVLink: system 255, component 190
#: (MAV_COMP_ID_MISSIONPLANNER).
GCS_SYSTEM, GCS_COMPONENT = 255, 190
