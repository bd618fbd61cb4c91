"""``catheter-slave``: the slave process from the command line."""
from __future__ import annotations

import sys

from shared.cli import run_cli

# name -> (module defining configure(parser) and run(args), one-line help); see shared.cli
COMMANDS: dict[str, tuple[str, str]] = {
    "run": ("slave.commands.run", "run the slave: Zenoh endpoint + fixed-rate loop, on hardware or --sim"),
    "calibrate": ("slave.commands.calibrate", "fit a catheter calibration file from a recorded calibration session"),
}


def main(argv: list[str] | None = None) -> int:
    return run_cli("catheter-slave", "Slave process next to the catheter: loop, drivers, estimation, control, safety.",
                   COMMANDS, argv, default="run")


if __name__ == "__main__":
    sys.exit(main())
