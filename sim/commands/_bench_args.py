"""Arguments shared by the subcommands that build a bench: ``--bench NAME`` (a named bench
configuration, :data:`sim.config.BENCHES`), and for the bench experiments ``--config FILE``
and ``--set key=value``."""
from __future__ import annotations

import argparse

from sim.config import BENCHES, BenchConfig, bench_path, load_bench_config, parse_overrides, with_overrides


def add_bench_name_argument(parser: argparse.ArgumentParser) -> None:
    """``--bench NAME`` (default ``default``); an unknown name is a one-line error listing the names."""
    parser.add_argument("--bench", default="default", metavar="NAME",
                        help=f"named bench configuration: {', '.join(BENCHES)} (default: default)")


def add_bench_arguments(parser: argparse.ArgumentParser) -> None:
    add_bench_name_argument(parser)
    parser.add_argument("--config", metavar="FILE", help="bench configuration JSON (instead of --bench)")
    parser.add_argument("--set", dest="overrides", action="append", metavar="KEY=VALUE",
                        help="override a bench parameter, e.g. --set tissue.stiffness=120 (repeatable)")


def bench_file(args: argparse.Namespace) -> str:
    """The configuration file ``--config`` or ``--bench`` names (ValueError if both are given)."""
    config = getattr(args, "config", None)
    if config is not None and args.bench != "default":
        raise ValueError("--config and --bench: give one of them")
    return str(config) if config is not None else str(bench_path(args.bench))


def bench_from_args(args: argparse.Namespace) -> BenchConfig:
    return with_overrides(load_bench_config(bench_file(args)), parse_overrides(getattr(args, "overrides", None)))
