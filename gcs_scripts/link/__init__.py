"""The ground side's links to a vehicle: MAVLink (pymavlink connection, tlog), the Zenoh client
session, and free ports on loopback."""
