"""dobcbf.bridge: the inline MAVLink/CAN safety-filter process."""
