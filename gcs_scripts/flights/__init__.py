"""Flying the paper's scenarios: offline (``morphquad sim``), over MAVLink (``morphquad fly``
and its missions), and the QGroundControl buttons for the fold command."""
