"""MAVLink 2 link, codec, clock and the simulated vehicle process."""
