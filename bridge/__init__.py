"""dobcbf.bridge: the inline MAVLink/CAN safety-filter process (``dobcbf-bridge``).

Modules, one job each:

- ``transport``: byte transports behind one interface (udpin, udpout, tcp, tcpin)
- ``mavlink_link``: MAVLink 2 framing, signing and counters on a transport
- ``routing``: the MAVLink routing rules for forwarded frames
- ``dronecan_link``: DroneCAN messages over any python-can bus (virtual, remote, hardware)
- ``wire``: how the 2D models' states and inputs ride in MAVLink and DroneCAN messages
- ``config``: defaults, TOML file, overrides, validation
- ``engine``, ``fmu_engine``: the filter engines (Python reference, C filter FMU via fmpy)
- ``failsafe``: the safe command
- ``supervisor``: the mode machine (failsafe modes, engine readiness, which command source acts),
  on an injected clock
- ``runtime``: the bridge's I/O loop, which feeds the supervisor events; ``cli``: the command line
"""
