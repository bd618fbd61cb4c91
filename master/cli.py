"""``catheter-master``: the master process from the command line."""
from __future__ import annotations

import sys

from shared.cli import run_cli

# name -> (module defining configure(parser) and run(args), one-line help); see shared.cli
COMMANDS: dict[str, tuple[str, str]] = {
    "console": ("master.commands.console", "operator console: keyboard, scripted session or serial knob; force feedback, viewer, log"),
    "report": ("master.commands.report", "plots and JSON summary of an MCAP session log"),
}


def main(argv: list[str] | None = None) -> int:
    return run_cli("catheter-master", "Operator console: targets out, force feedback in, viewer, logs.",
                   COMMANDS, argv, default="console")


if __name__ == "__main__":
    sys.exit(main())
