"""The simulated bench, in two layers.

The **plant** is the physical bench: ground-truth catheter physics, actuation, moving tissue,
sensors, rendered camera frames and the protocol-level device emulators. It imports only the
project's :mod:`shared` (not :mod:`shared.models`, the models it is used to test) and other plant
modules, never the slave or the master, so nothing the controller computes can leak into the
truth it is checked against. ``tests/test_plant_imports.py`` holds it to that.

The **harness** runs the slave against the plant (scenarios, calibration sessions and studies,
the demo, the command lines); it may import anything.
"""

PLANT = (
    "sim.actuation", "sim.camera", "sim.config", "sim.contact", "sim.force_sensor", "sim.render",
    "sim.rod", "sim.soft_tissue", "sim.strain_sensor", "sim.tissue", "sim.tissue_texture", "sim.world",
    "sim.emulators", "sim.emulators.force_source", "sim.emulators.netft", "sim.emulators.pty_port",
    "sim.emulators.stage", "sim.emulators.zaber_ascii", "sim.emulators.zaber_binary",
    "sim.emulators.video", "sim.emulators.strain_adc",
)
"""Modules of the plant."""

HARNESS = (
    "sim.scenarios", "sim.calibration_session", "sim.experiments", "sim.identify", "sim.linkproxy",
    "sim.commands", "sim.cli", "sim.reproduce",
)
"""Modules (and packages) of the harness."""
