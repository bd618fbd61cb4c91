"""Arguments shared by the bench-experiment subcommands: ``--config FILE`` and ``--set key=value``."""
from __future__ import annotations

import argparse

from sim.config import BenchConfig, load_bench_config, parse_overrides, with_overrides


def add_bench_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", metavar="FILE", help="bench configuration JSON (default: sim/bench_default.json)")
    parser.add_argument("--set", dest="overrides", action="append", metavar="KEY=VALUE",
                        help="override a bench parameter, e.g. --set tissue.stiffness=120 (repeatable)")


def bench_from_args(args: argparse.Namespace) -> BenchConfig:
    return with_overrides(load_bench_config(args.config), parse_overrides(args.overrides))
