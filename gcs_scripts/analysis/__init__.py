"""Flights read with the field's own tools: PX4 ULog logs (``flight.ulg``, ``flight_log``).
All of it reads run directories, as an outside tool would; nothing here is imported by the
loop."""
