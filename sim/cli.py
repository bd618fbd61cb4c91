"""``catheter-sim``: the simulated bench from the command line."""
from __future__ import annotations

import sys

from shared.cli import run_cli

# name -> (module defining configure(parser) and run(args), one-line help); see shared.cli
COMMANDS: dict[str, tuple[str, str]] = {
    "static-sweep": ("sim.commands.static_sweep", "free-space tip angle vs knob displacement, push and pull"),
    "frequency-response": ("sim.commands.frequency_response", "Table 6.1 features of a sinusoidal knob sweep"),
    "render": ("sim.commands.render", "one camera frame at a knob position (optionally pressing with a force) and its truth"),
    "demo": ("sim.commands.demo", "the main job: simulated slave + scripted master over Zenoh; log, report, metrics"),
    "scenario": ("sim.commands.scenario", "closed-loop scenario (static-wall, angle-track, moving-wall, freq-step, cardiac) -> metrics"),
    "reproduce": ("sim.commands.reproduce", "the thesis' tables and key figures on the simulated bench -> report.md, results.json"),
    "limits": ("sim.commands.limits", "per heart rate: the actuator's own force limit (optimised handle) beside PID-only and compensated"),
    "calibration-session": ("sim.commands.calibration_session",
                            "record a calibration session on the simulated bench (for catheter-slave calibrate)"),
    "bench": ("sim.commands.bench", "device emulators (Zaber binary/ASCII on ptys, Net F/T RDT on UDP) until SIGINT/SIGTERM"),
}


def main(argv: list[str] | None = None) -> int:
    return run_cli("catheter-sim", "Simulated catheter bench: sweeps, rendering, device emulators, scenarios, demo.",
                   COMMANDS, argv)


if __name__ == "__main__":
    sys.exit(main())
