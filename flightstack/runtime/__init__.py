"""Flying a controller: in process (``runner``), over MAVLink (``offboard``), and the
two-process flight that the demo and the campaign share (``two_process``)."""
