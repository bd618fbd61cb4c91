"""The simulated bench's calibration file, made as a user makes one on the real bench.

1. Record a calibration session on the simulated bench through its sensors
   (``sim.calibration_session.generate_session``: stage read-back, camera frames and tracker,
   force sensor; the walls of ``sim.scenarios.walls.CALIBRATION_WALLS``).
2. Fit it with the code of ``catheter-slave calibrate`` (``slave.calibrate.calibrate_session``),
   the project's only fitter.

The scenarios, the demo and ``catheter-slave run --sim`` take the file this gives. Both steps
are cached in the per-user cache directory (``cache_dir``): the session keyed on the bench
configuration (the catheter, actuation, sensors and tissue material; where the wall stands
does not matter, the session places its own), the seed and a hash of the recording code's
source (the plant and the recorder); the fit keyed on the session's content (its JSON and
every frame) and a hash of the fitting code's source. An edited recorder or fitter never
reuses a stale result. Entries are written to a temporary name and renamed into place, so
concurrent processes at worst both compute the same entry. A session with its frames is large
(~100 MB), so only the ``KEEP_SESSIONS`` most recently used are kept.
"""
from __future__ import annotations

import functools
import hashlib
import json
import os
import shutil
import sys
import tempfile
from pathlib import Path

from shared.calibration import Calibration, load_calibration, save_calibration
from sim import PLANT
from sim.config import BENCHES, BenchConfig

CACHE_ENV = "CATHETER_CACHE_DIR"
"""Environment variable that, when set, names the cache directory outright."""

_ROOT = Path(__file__).resolve().parents[2]
def _module_paths(modules: tuple[str, ...]) -> tuple[str, ...]:
    """Source paths (relative to the project root) of dotted module names (a package: its
    ``__init__.py``)."""
    out = []
    for m in modules:
        rel = m.replace(".", "/")
        out.append(f"{rel}.py" if (_ROOT / f"{rel}.py").exists() else f"{rel}/__init__.py")
    return tuple(out)


RECORDER_SOURCES = _module_paths(PLANT) + ("sim/calibration_session.py", "sim/scenarios/walls.py", "shared/*.py")
"""The recording code: the plant (``sim.PLANT``), the recorder and its wall sets, and the
``shared`` modules the plant imports."""
FITTER_SOURCES = ("slave/calibrate.py", "slave/estimation/response.py", "slave/vision/*.py",
                  "shared/calibration.py", "shared/models/*.py", "shared/units.py")
"""The fitting code of ``catheter-slave calibrate`` and everything it computes with."""

KEEP_SESSIONS = len(BENCHES) + 2
"""Recorded sessions kept in the cache (most recently used first): one per named bench, so a
sweep over the variants (``bench/robustness.py``) does not evict the one it needs next, and two
for benches with overrides (an effect switched off)."""

_MEMO: dict[str, Calibration] = {}


def cache_dir() -> Path:
    """``$CATHETER_CACHE_DIR``, else ``$XDG_CACHE_HOME/catheter-teleop``, else
    ``~/.cache/catheter-teleop`` (created)."""
    explicit = os.environ.get(CACHE_ENV)
    if explicit:
        path = Path(explicit)
    else:
        base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
        path = Path(base) / "catheter-teleop"
    path.mkdir(parents=True, exist_ok=True)
    return path


def source_hash(patterns: tuple[str, ...]) -> str:
    """SHA-256 over the project source files matching ``patterns`` (paths relative to the
    project root, glob patterns), names and contents."""
    h = hashlib.sha256()
    for pattern in patterns:
        for path in sorted(_ROOT.glob(pattern)):
            h.update(str(path.relative_to(_ROOT)).encode())
            h.update(path.read_bytes())
    return h.hexdigest()


def _bench_key(cfg: BenchConfig, seed: int) -> str:
    d = cfg.to_dict()
    tissue = dict(d.get("tissue", {}))
    tissue.pop("point", None)        # the session places its own walls
    tissue.pop("normal", None)
    d["tissue"] = tissue
    blob = json.dumps({"cfg": d, "seed": seed, "code": source_hash(RECORDER_SOURCES)}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:20]


def session_hash(session_path: Path) -> str:
    """SHA-256 of a session's content: its JSON and every file under its ``frames/``."""
    h = hashlib.sha256(session_path.read_bytes())
    frames = session_path.parent / "frames"
    if frames.is_dir():
        for f in sorted(frames.iterdir()):
            h.update(f.name.encode())
            h.update(f.read_bytes())
    return h.hexdigest()


def _say(msg: str, verbose: bool) -> None:
    if verbose:
        print(f"calibration: {msg}", file=sys.stderr, flush=True)


def recorded_session(cfg: BenchConfig, seed: int = 0, verbose: bool = True) -> Path:
    """The session file of a calibration session recorded on the bench ``cfg`` (cached)."""
    from sim.calibration_session import generate_session
    target = cache_dir() / "sessions" / _bench_key(cfg, seed)
    path = target / "session.json"
    if path.exists():
        os.utime(target)                                  # most recently used
        return path
    _say("recording a calibration session on the simulated bench (cached for next time)", verbose)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent))
    try:
        generate_session(tmp, cfg, seed=seed,
                         progress=(lambda m: print(f"\r  {m}   ", end="", file=sys.stderr, flush=True)) if verbose else None)
        if verbose:
            print(file=sys.stderr)
        try:
            os.rename(tmp, target)
        except OSError:              # another process got there first: keep its copy
            if not path.exists():
                raise
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    _prune(target.parent, KEEP_SESSIONS)
    return path


def _prune(sessions: Path, keep: int) -> None:
    """Remove all but the ``keep`` most recently used session directories (not temporary ones)."""
    done = sorted((d for d in sessions.iterdir() if d.is_dir() and not d.name.startswith(".")),
                  key=lambda d: d.stat().st_mtime, reverse=True)
    for old in done[keep:]:
        shutil.rmtree(old, ignore_errors=True)


def fitted_calibration(session_path: str | os.PathLike, verbose: bool = True) -> Calibration:
    """``catheter-slave calibrate``'s fit of the session at ``session_path`` (cached)."""
    from slave.calibrate import ProgressBar, calibrate_session
    session_path = Path(session_path)
    code = _loaded_fitter_hash()
    key = hashlib.sha256((session_hash(session_path) + code).encode()).hexdigest()[:20]
    path = cache_dir() / "calibrations" / f"{key}.json"
    if path.exists():
        try:
            return load_calibration(path)
        except ValueError:
            pass                      # unreadable: fit again and overwrite
    _say(f"fitting {session_path} (catheter-slave calibrate; cached for next time)", verbose)
    bar = ProgressBar() if verbose else None
    try:
        cal, _ = calibrate_session(session_path, progress=bar)
    finally:
        if bar is not None:
            bar.close()
    if source_hash(FITTER_SOURCES) != code:  # the files changed since this process loaded them
        _say("the fitting code changed while this process ran: the fit is not cached", verbose)
        return cal
    path.parent.mkdir(parents=True, exist_ok=True)
    save_calibration(cal, path)
    return cal


@functools.cache
def _loaded_fitter_hash() -> str:
    """``source_hash(FITTER_SOURCES)`` as of this process' first fit (after the fitter was
    imported): the code that runs, not what the files hold later."""
    return source_hash(FITTER_SOURCES)


def bench_calibration(cfg: BenchConfig, seed: int = 0, verbose: bool = True) -> Calibration:
    """The calibration file of the bench ``cfg``: a session recorded on it, fitted (both cached)."""
    key = _bench_key(cfg, seed)
    if key not in _MEMO:
        _MEMO[key] = fitted_calibration(recorded_session(cfg, seed, verbose), verbose)
    return _MEMO[key]
