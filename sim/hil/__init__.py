"""dobcbf.sim.hil: the software hardware-in-the-loop stubs around the bridge.

``plant`` emulates the vehicle (``dobcbf-plant``), ``policy`` streams a controller's commands
(``dobcbf-policy``); both speak MAVLink / DroneCAN to the bridge as real hardware would.
"""
