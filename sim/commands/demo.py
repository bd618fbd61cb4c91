"""``catheter-sim demo``: the main job. A simulated slave process (``catheter-slave --sim``) and
a master process running the scripted demo session over Zenoh on loopback: enable, approach,
contact, hold 20 gf on beating tissue without and with motion compensation, the handle held
fixed (for the FTI ratio), release. Prints the summary, writes the MCAP log and the report
(plots + summary.json); with ``--json`` the last line of output is one JSON object holding
the scenario metrics of docs/commands.md (plus ``measured_gaps``: measured messages lost and not
recovered from the slave's history, ``measured_recovered``, ``faults`` and ``windows``: per script
step the force RMS error, mean, max and in-band share); the default tissue is a 1.2 Hz cardiac
waveform of 5 mm with 2 mm of respiration; with ``--view`` the master serves a meshcat view and
prints its address.

``--hardware``: the slave process runs on its real drivers against the emulated bench instead —
``catheter-sim bench`` in a third process (one simulated World behind the Zaber stage on a pty,
the Net F/T box on UDP and the camera as an MJPEG stream on loopback), ``catheter-slave run``
with ``--zaber-binary``, ``--netft`` and ``--camera`` on them, the same scripted master.
"""
from __future__ import annotations

import argparse
import json
import math
import signal
import socket
import subprocess
import sys
from importlib import resources
from pathlib import Path

from shared.cli import print_json

from shared.metrics import KEYS as METRIC_KEYS
from sim.commands._bench_args import add_bench_name_argument
from sim.config import bench_path

BASELINE_STEP = "fixed"
"""The script step whose handle value the demo sets to the measured touching knob position."""


def session_script(template: Path, fixed_handle_mm: float, out: Path) -> Path:
    """The demo script ``template`` with the ``fixed`` step's knob position set, written to ``out``."""
    import tomllib
    doc = tomllib.loads(template.read_text())
    steps = [st for st in doc.get("step", []) if st.get("label") == BASELINE_STEP]
    if len(steps) != 1:
        raise ValueError(f"script: {template.name} needs exactly one step labelled {BASELINE_STEP!r}")
    steps[0]["value_mm"] = round(float(fixed_handle_mm), 3)
    out.write_text(_toml(doc))
    return out


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a TOML basic string
    raise ValueError(f"script: cannot write {type(v).__name__} values")


def _toml(doc: dict) -> str:
    """A session document (top-level scalars + ``[[step]]`` tables of scalars) as TOML."""
    lines = [f"{k} = {_toml_value(v)}" for k, v in doc.items() if k != "step"]
    for st in doc.get("step", []):
        lines += ["", "[[step]]", *(f"{k} = {_toml_value(v)}" for k, v in st.items())]
    return "\n".join(lines) + "\n"


def touching_handle_mm(seed: int, bench: str = "default") -> float:
    """Knob position (mm) at which the tip touches the still tissue at its rest position,
    measured on the simulated bench (``bench``: its name) as the scenarios do it (creeping
    the knob up, force sensor)."""
    from sim.config import load_bench
    from sim.scenarios.moving import touch_handle
    return touch_handle(load_bench(bench), {"seed": seed, "handle0_mm": 14.0}) * 1e3


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("--duration", type=float, help="session length, s (the script's 30 s timeline is scaled to it)")
    p.add_argument("--log", metavar="FILE.mcap", default="catheter-demo.mcap", help="session log (default %(default)s)")
    p.add_argument("--report", metavar="DIR", help="report folder (default: LOG_report/ beside the log)")
    p.add_argument("--json", action="store_true", help="last line: one JSON object with the scenario metrics")
    p.add_argument("--view", action="store_true", help="meshcat viewer (prints its address)")
    p.add_argument("--calibration", default="auto", metavar="auto|none|FILE",
                   help="slave calibration: a catheter-slave calibrate FILE; 'auto' records a calibration session "
                        "on the simulated bench and fits it (once, cached), 'none' skips "
                        "the sensorless estimate")
    p.add_argument("--tissue-freq-hz", type=float, default=1.2, help="heart rate of the simulated tissue, Hz")
    p.add_argument("--tissue-amplitude-mm", type=float, default=5.0, help="heartbeat half excursion, mm")
    p.add_argument("--tissue-resp-mm", type=float, default=2.0, help="respiration half excursion, mm (0: none)")
    p.add_argument("--seed", type=int, default=0)
    add_bench_name_argument(p)
    p.add_argument("--port", type=int, default=0, help="slave's TCP port on 127.0.0.1 (default: a free one)")
    p.add_argument("--hardware", action="store_true",
                   help="the slave on its real drivers against `catheter-sim bench` (pty, UDP, camera stream)")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _log(msg: str) -> None:
    print(f"demo: {msg}", file=sys.stderr, flush=True)


def _sim_slave(args, endpoint: str, run_s: float) -> list[str]:
    """``catheter-slave run --sim``: the slave on the in-process simulated bench."""
    return [sys.executable, "-m", "slave.cli", "run", "--sim", "--listen", endpoint, "--calibration", args.calibration,
            "--tissue-motion", "cardiac", "--tissue-freq-hz", str(args.tissue_freq_hz),
            "--tissue-amplitude-mm", str(args.tissue_amplitude_mm), "--tissue-resp-mm", str(args.tissue_resp_mm),
            "--seed", str(args.seed), "--duration", str(run_s), "--bench-config",
            str(bench_path(getattr(args, "bench", "default")))]


def hardware_calibration(spec: str, out: Path, bench: str = "default") -> str:
    """The calibration file the hardware slave runs on: ``auto`` = the file the in-process slave
    uses (a calibration session recorded on the simulated bench ``bench`` (its name) through its
    sensors and fitted by ``catheter-slave calibrate``'s code, cached), written to ``out``; else
    ``spec`` as given (a file, or ``none``). The one place the hardware demo chooses it."""
    if spec != "auto":
        return spec
    from shared.calibration import save_calibration
    from sim.config import load_bench
    from sim.scenarios.setup import calibration_for
    save_calibration(calibration_for(load_bench(bench), verbose=True), out)
    return str(out)


def start_bench(args, link_dir: Path, control: bool = False) -> tuple[subprocess.Popen, dict]:
    """``catheter-sim bench`` with the demo's beating tissue; returns (process, its first JSON line)."""
    cmd = [sys.executable, "-m", "sim.cli", "bench", "--json", "--link-dir", str(link_dir), "--force-from", "ascii",
           "--rdt-rate", "500",
           "--tissue-motion", "cardiac", "--tissue-freq-hz", str(args.tissue_freq_hz),
           "--tissue-amplitude-mm", str(args.tissue_amplitude_mm), "--tissue-resp-mm", str(args.tissue_resp_mm),
           "--seed", str(args.seed), "--bench", getattr(args, "bench", "default")]
    if control:
        cmd.append("--control")
    bench = subprocess.Popen(cmd, stdout=subprocess.PIPE, stdin=subprocess.PIPE if control else subprocess.DEVNULL,
                             stderr=None, text=True)
    line = bench.stdout.readline()
    if not line:
        raise ValueError(f"bench: exited before it was ready (status {bench.wait()})")
    return bench, json.loads(line)


HARDWARE_LIMITS = {"limits.force_sensor_timeout": 0.15, "limits.camera_timeout": 0.5,
                   "limits.watchdog_timeout": 0.25}
"""Staleness limits of the hardware demo (s): three processes on one (shared) machine share its
cores with the emulated devices, whose force records and frames then arrive with scheduling
gaps a real Net F/T box and camera do not have, and with the console, whose targets then
arrive with gaps a console on its own machine does not leave (0.11 s measured once in a CI
run); the slave's defaults (0.05 s, 0.25 s, and the 0.1 s watchdog) stay as they are for real
hardware."""
STAGE_TIMEOUT_S = 1.0
"""The hardware demo's stage reply timeout (s; the driver's default 0.5 s), for the same reason."""


def hardware_slave_command(endpoints: dict, endpoint: str, calibration: str, run_s: float,
                           extra: list[str] | None = None) -> list[str]:
    """``catheter-slave run`` on its real drivers at the emulated bench's ``endpoints``: the ASCII
    Zaber stage behind its stable link (115200 baud; the binary one's 9600 baud allows 25 moves a
    second, too few for the force loop the in-process demo runs), the Net F/T box, the camera stream (with its calibration,
    its delivery latency, the catheter's marker-to-tip distance, the wall's normal and the rendered
    frames' tip σ as the set-up gives them)."""
    from sim.scenarios.setup import RENDERED_TIP_SIGMA, default_bench
    bench = default_bench()
    cam = endpoints["camera_calibration"]
    nx, ny = bench.tissue.normal
    tip_offset_mm = (bench.catheter.tip_length - bench.catheter.marker_offsets[1]) * 1e3
    return [sys.executable, "-m", "slave.cli", "run", "--listen", endpoint,
            "--zaber-ascii", endpoints["links"]["zaber_ascii"], "--stage-poll-hz", "50",
            "--stage-timeout-s", repr(STAGE_TIMEOUT_S), "--netft", endpoints["netft"],
            "--camera", endpoints["camera"], "--mm-per-px", repr(cam["mm_per_px"]),
            "--base-px", *(repr(float(v)) for v in cam["base_px"]), "--tip-offset-mm", repr(tip_offset_mm),
            "--camera-latency-s", repr(endpoints["camera_latency_s"]),
            "--calibration", calibration, "--set", f"estimation.contact_direction={math.atan2(ny, nx)!r}",
            "--set", f"estimation.tip_position_sigma={RENDERED_TIP_SIGMA!r}",
            *(a for k, v in HARDWARE_LIMITS.items() for a in ("--set", f"{k}={v!r}")),
            "--duration", str(run_s), *(extra or [])]


def stop_process(proc: subprocess.Popen | None) -> None:
    """End a child process: SIGTERM, then SIGKILL after 10 s (None or already ended: nothing)."""
    if proc is not None and proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def run(args) -> int:
    script = resources.files("master") / "sessions" / "demo.toml"
    from master.inputs import load_script
    _, end, _ = load_script(str(script))
    if args.duration is not None and not (args.duration >= 5.0):
        raise ValueError(f"duration: at least 5 s, got {args.duration}")
    scale = (args.duration / end) if args.duration else 1.0
    log = Path(args.log)
    if log.suffix != ".mcap":
        raise ValueError(f"log: must end in .mcap, got {args.log!r}")
    report = Path(args.report) if args.report else log.with_name(log.stem + "_report")
    report.mkdir(parents=True, exist_ok=True)
    fixed_mm = touching_handle_mm(args.seed, args.bench)
    _log(f"baseline: the tip touches the still tissue at a {fixed_mm:.2f} mm knob position")
    script = session_script(Path(str(script)), fixed_mm, report / "session.toml")
    port = args.port or _free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    py = sys.executable
    run_s = end * scale + 120.0
    bench = slave = None
    try:
        if args.hardware:
            calibration = hardware_calibration(args.calibration, report / "calibration.json", args.bench)
            bench, endpoints = start_bench(args, report)
            _log(f"emulated bench: stage {endpoints['links']['zaber_ascii']}, Net F/T {endpoints['netft']}, "
                 f"camera {endpoints['camera']}")
            slave_cmd = hardware_slave_command(endpoints, endpoint, calibration, run_s)
            _log(f"starting the slave on its drivers on {endpoint}")
        else:
            slave_cmd = _sim_slave(args, endpoint, run_s)
            _log(f"starting the simulated slave on {endpoint}")
        slave = subprocess.Popen(slave_cmd, stdout=subprocess.PIPE, stderr=None, text=True)
        ready = slave.stdout.readline()
        if not ready:
            raise ValueError(f"slave: exited before it was ready (status {slave.wait()})")
        _log(f"slave ready: {ready.strip()}")
        master_cmd = [py, "-m", "master.cli", "console", "--connect", endpoint, "--script", str(script),
                      "--time-scale", repr(scale), "--log", str(log), "--report", str(report), "--no-console", "--json"]
        if args.view:
            master_cmd.append("--view")
        _log(f"running the scripted session ({end * scale:.0f} s): enable, approach, contact, hold 20 gf, "
             "motion compensation, fixed handle, release")
        out = subprocess.run(master_cmd, stdout=subprocess.PIPE, stderr=None, text=True)
        if out.returncode != 0:
            raise ValueError(f"master: exited with status {out.returncode}")
        summary = json.loads(out.stdout.strip().splitlines()[-1])
    finally:
        stop_process(slave)
        stop_process(bench)
    metrics = summary.get("metrics", {})
    result = {k: metrics.get(k) for k in METRIC_KEYS}
    result["windows"] = metrics.get("windows", {})
    result.update(log=str(log), report=str(report), fixed_handle_mm=fixed_mm, servo_sent=summary["servo_sent"],
                  measured_received=summary["measured_received"], measured_gaps=summary["measured_gaps"],
                  measured_recovered=summary["measured_recovered"],
                  rtt_p50_us=summary["rtt_p50_us"], rtt_p99_us=summary["rtt_p99_us"],
                  rejected=summary["final"]["rejected"], faults=summary["final"]["faults"],
                  hardware=bool(args.hardware))
    lines = [f"session log: {log}", f"report: {report}/ (force.png, ripple.png, fti.png, tip_angle.png, "
             "handle.png, frequency.png, summary.json)"]
    for k in METRIC_KEYS:
        v = result[k]
        lines.append(f"  {k:24s} {'--' if v is None else format(v, '.3f')}")
    for label, w in result["windows"].items():
        lines.append(f"  window {label:16s} " + ", ".join(
            f"{k} {'--' if v is None else format(v, '.2f')}" for k, v in w.items()))
    print("\n".join(lines), flush=True)
    if args.json:
        print_json(result)
    return 0
