"""Protocol-level device emulators: the bench's hardware as byte streams.

``zaber_binary`` (T-Series binary) and ``zaber_ascii`` (A/X-Series ASCII) serve a
``stage.StageModel`` on a pseudo-terminal through ``pty_port.SerialEmulator``; ``netft``
serves ATI Net F/T RDT over UDP from a ``force_source.ForceSource`` (a spring wall or the
simulated ``sim.world.World``). ``catheter-sim bench`` starts all three.
"""
