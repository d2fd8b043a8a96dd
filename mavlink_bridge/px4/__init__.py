"""What a PX4 autopilot shows a MAVLink client: modes, parameters, telemetry, commands.

Pure modules (no sockets) used by the simulated vehicle, each with its own tests:
:mod:`.modes` (custom_mode encoding and names), :mod:`.airframe` (the PX4 airframe of a URDF),
:mod:`.params` (the parameter table and its wire encoding), :mod:`.telemetry` (the streamed
messages and their rates), :mod:`.position_control` (the vehicle's onboard position
controller, a stand-in for PX4's) and :mod:`.commander` (arming, modes, failsafes).
"""
