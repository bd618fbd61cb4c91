"""What several row producers share in one reproduction run, each computed once.

* recorded calibration sessions of the simulated bench (``sim.calibration_session``): seed 0
  is the training session, seed 1 the held-out one the calibration never sees;
* the calibration fitted from the training session (``slave.calibrate.calibrate_session``,
  what ``catheter-slave calibrate`` writes) and the held-out session seen through the same
  vision;
* closed-loop scenario runs (``sim.scenarios.run_scenario``) by name and settings;
* other ``catheter-sim`` commands run as the user would run them (a subprocess), for the
  commands that other parts of the project provide.
"""
from __future__ import annotations

import json
import shlex
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

TRAIN_SEED = 0
HELD_OUT_SEED = 1


QUICK_SAMPLES_PER_HANDLE = 6
QUICK_EXTRAS = {"sweep_freqs_hz": (0.25, 1.0), "sweep_cycles": 2, "press_walls": ()}
"""A quick run's session, where the plan has these fields: a short frequency sweep and no
sliding presses on calibration walls (the reproduction's rows read the free-space sweep and the
force-deflection samples, and the calibration's PRB, handle map and EI)."""


def session_plan(quick: bool):
    """The calibration-session plan of a run: the default, or fewer samples in a quick run
    (:data:`QUICK_EXTRAS` only where the plan has those fields)."""
    from dataclasses import fields

    from sim.calibration_session import SessionPlan
    if not quick:
        return SessionPlan()
    names = {f.name for f in fields(SessionPlan)}
    extra = {k: v for k, v in QUICK_EXTRAS.items() if k in names}
    return SessionPlan(samples_per_handle=QUICK_SAMPLES_PER_HANDLE, **extra)


@dataclass
class Figure:
    """A PNG the report embeds: file name in the output directory, caption, thesis item."""

    name: str
    caption: str
    item: str


@dataclass
class Context:
    """One run's output directory, its size (``quick``), progress reporting and caches."""

    out: Path
    quick: bool = False
    progress: Callable[[str], None] = lambda message: None
    figures: list[Figure] = field(default_factory=list)
    timing: dict[str, float] = field(default_factory=dict)
    """Wall seconds per thesis item (the runner fills it in)."""
    _cache: dict[Any, Any] = field(default_factory=dict)

    def memo(self, key: Any, compute: Callable[[], Any]) -> Any:
        """``compute()`` once per run for ``key``."""
        if key not in self._cache:
            self._cache[key] = compute()
        return self._cache[key]

    # ------------------------------------------------------------------ sessions
    def session(self, seed: int) -> Path:
        """Path of the calibration session recorded with ``seed`` (recorded on first use)."""
        key = ("session", seed)
        if key not in self._cache:
            from sim.calibration_session import generate_session
            plan = session_plan(self.quick)
            self.progress(f"recording calibration session (seed {seed})")
            self._cache[key] = generate_session(self.out / "sessions" / f"seed{seed}", plan=plan, seed=seed)
        return self._cache[key]

    def session_command(self, seed: int) -> str:
        n = f" --samples-per-handle {QUICK_SAMPLES_PER_HANDLE} (no wall presses, a shorter frequency sweep)" if self.quick else ""
        return f"catheter-sim calibration-session record DIR --seed {seed}{n}"

    def calibration(self) -> tuple[Any, dict]:
        """(Calibration, fit report) from the training session."""
        if "calibration" not in self._cache:
            from slave.calibrate import calibrate_session
            path = self.session(TRAIN_SEED)
            self.progress("calibrating from the training session")
            self._cache["calibration"] = calibrate_session(path)
        return self._cache["calibration"]

    def measured(self, seed: int) -> tuple[list, list]:
        """The session's (free-space, loaded) samples through the slave's vision."""
        key = ("measured", seed)
        if key not in self._cache:
            from slave.calibrate import load_session, measure_session
            self.progress(f"vision on the session (seed {seed})")
            self._cache[key] = measure_session(load_session(self.session(seed)))
        return self._cache[key]

    def truth(self, seed: int) -> dict:
        """The session's ground truth (``truth`` of the session file)."""
        return json.loads(self.session(seed).read_text())["truth"]

    # ------------------------------------------------------------------ scenarios
    def scenario(self, name: str, settings: dict[str, Any]) -> tuple[dict | None, str, str | None]:
        """(metrics or None, the equivalent command line, error or None) of a closed-loop
        scenario; a setting the scenario rejects comes back as the error."""
        pairs = [f"{k}={_fmt(v)}" for k, v in settings.items()]
        command = "catheter-sim scenario " + name + "".join(f" --set {p}" for p in pairs) + " --json"
        key = ("scenario", name, tuple(pairs))
        if key not in self._cache:
            from sim.scenarios import run_scenario
            self.progress(f"scenario {name} {' '.join(pairs)}")
            try:
                self._cache[key] = (run_scenario(name, pairs), None)
            except ValueError as exc:
                self._cache[key] = (None, str(exc))
        metrics, error = self._cache[key]
        return metrics, command, error

    # ------------------------------------------------------------------ other commands
    def command(self, args: list[str], timeout_s: float = 900.0) -> tuple[Any, str, str | None]:
        """(the JSON of the last stdout line or None, the command line, error or None) of
        ``catheter-sim ARGS``, run as a separate process."""
        line = "catheter-sim " + " ".join(shlex.quote(a) for a in args)
        key = ("command", tuple(args))
        if key not in self._cache:
            self.progress(line)
            try:
                proc = subprocess.run([sys.executable, "-m", "sim.cli", *args], capture_output=True, text=True,
                                      timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self._cache[key] = (None, f"timed out after {timeout_s:.0f} s")
            else:
                if proc.returncode != 0:
                    err = (proc.stderr.strip().splitlines() or [f"exit status {proc.returncode}"])[-1]
                    self._cache[key] = (None, err)
                else:
                    lines = proc.stdout.strip().splitlines()
                    try:
                        self._cache[key] = (json.loads(lines[-1]), None)
                    except (IndexError, ValueError):
                        self._cache[key] = (None, "no JSON on stdout")
        value, error = self._cache[key]
        return value, line, error

    def figure(self, name: str, caption: str, item: str) -> Path:
        """Register a figure; returns the path to save it to."""
        self.figures.append(Figure(name, caption, item))
        return self.out / name


def _fmt(v: Any) -> str:
    if isinstance(v, bool):
        return "on" if v else "off"
    return str(v)


__all__ = ["Context", "Figure", "TRAIN_SEED", "HELD_OUT_SEED"]
