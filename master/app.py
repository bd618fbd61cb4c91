"""The master's loop: input device → operator state → ``master/servo`` at a fixed rate,
``slave/feedback`` → feedback rendering → device, console and viewer refresh, session log.

With the slave's published limits (:class:`master.limits.SlaveLimits`) every target is clamped
to them before it is sent; the first clamp of a mode is reported (``notices``, the console's
status line, ``on_notice``), not every target.
"""
from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field

from master.feedback import FeedbackRenderer
from master.inputs import InputDevice
from master.limits import SlaveLimits
from master.link import MasterLink
from master.operator import OperatorState, apply
from shared.units import GF, MM


@dataclass
class AppStats:
    steps: int = 0
    commands: list[tuple[float, str]] = field(default_factory=list)
    overruns: int = 0
    feedback_suspect_steps: int = 0
    """Steps whose force feedback was zeroed because of a burst of invalid ``slave/feedback``."""
    warnings: list[tuple[float, str]] = field(default_factory=list)
    clamped: int = 0
    """Targets sent clamped to the slave's limits."""
    max_sent: dict[str, float] = field(default_factory=dict)
    """Largest target value sent per mode (SI)."""


def _show(mode: str, value: float) -> str:
    """A target in the clinician's units."""
    return {"force": f"{value / GF:.1f} gf", "handle": f"{value / MM:.2f} mm",
            "angle": f"{math.degrees(value):.1f} deg"}.get(mode, f"{value:g}")


class MasterApp:
    """``rate_hz``: servo stream rate; the console redraws at ``console_hz``, the viewer at its own rate."""

    def __init__(self, link: MasterLink, device: InputDevice, renderer: FeedbackRenderer | None = None,
                 console=None, viewer=None, rate_hz: float = 500.0, console_hz: float = 10.0,
                 state: OperatorState | None = None, limits: SlaveLimits | None = None,
                 on_notice=None) -> None:
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"rate_hz: must be > 0, got {rate_hz!r}")
        self.link = link
        self.device = device
        self.renderer = renderer or FeedbackRenderer()
        self.console = console
        self.viewer = viewer
        self.period = 1.0 / rate_hz
        self.console_period = 1.0 / console_hz
        self.state = state or OperatorState()
        self.stats = AppStats()
        self.last_cue = None
        self._t0: float | None = None
        self._suspect = False
        self.limits = limits
        self.on_notice = on_notice
        """Called with each notice text (the console without a screen prints them to stderr)."""
        self.notices: list[str] = []
        self._clamping: set[str] = set()

    def _notice(self, text: str) -> None:
        self.notices.append(text)
        if self.on_notice is not None:
            self.on_notice(text)

    def target_to_send(self, mode: str, value: float) -> float:
        """``value`` clamped to the slave's limits; a notice when a mode starts or stops being clamped."""
        if self.limits is None:
            return value
        sent = self.limits.clamp(mode, value)
        if sent != value:
            self.stats.clamped += 1
            if mode not in self._clamping:
                self._clamping.add(mode)
                self._notice(f"{mode} target {_show(mode, value)} beyond the slave's limit: "
                             f"sending {_show(mode, sent)}")
        elif mode in self._clamping:
            self._clamping.discard(mode)
        return sent

    def step(self, now: float) -> None:
        """One iteration at ``now`` (s since start)."""
        for action in self.device.poll(now):
            self.state, command = apply(self.state, action)
            if command is not None:
                self.link.send_command(command)
                self.stats.commands.append((now, command))
        st = self.state
        value = self.target_to_send(st.mode, st.value)
        if value > self.stats.max_sent.get(st.mode, -math.inf):
            self.stats.max_sent[st.mode] = value
        self.link.send_servo(st.mode, value, st.motion_compensation, st.clutch)
        snap = self.link.snapshot()
        fb = snap.get("feedback")
        t_fb = self.link.received_at.get("feedback")
        age = time.monotonic() - t_fb if t_fb is not None else None
        if self.link.feedback_suspect():  # invalid feedback is stale feedback, never a force
            age = None
            if self.stats.feedback_suspect_steps == 0 or not self._suspect:
                self.stats.warnings.append((now, "invalid slave/feedback burst: force feedback zeroed"))
                if self.console is None:
                    print(f"warning: {self.stats.warnings[-1][1]} (t={now:.2f} s)", file=sys.stderr, flush=True)
            self._suspect = True
            self.stats.feedback_suspect_steps += 1
        else:
            self._suspect = False
        self.link.flush_inbound_events(now)
        cue = self.renderer.render(fb.get("force") if fb else None, age)
        self.last_cue = cue
        self.device.feedback(cue)
        if self.viewer is not None:
            self.viewer.update(snap.get("shape"), snap.get("measured"), force=fb.get("force") if fb else None,
                               band=cue.band)
        self.stats.steps += 1

    def run(self, duration: float | None = None) -> AppStats:
        """Until the device finishes, the operator quits, or ``duration`` s."""
        from master.console import render_screen
        t0 = time.monotonic()
        self._t0 = t0
        deadline = t0
        next_draw = t0
        while True:
            now = time.monotonic()
            rel = now - t0
            if self.state.quit or self.device.finished or (duration is not None and rel >= duration):
                break
            self.step(rel)
            if self.console is not None and now >= next_draw:
                next_draw = now + self.console_period
                self.console.draw(render_screen(self.state, self.link.snapshot(), self.link.latency(),
                                                self.link.slave_alive, list(self.link.events)[-1:],
                                                inbound=self.link.inbound.rejected,
                                                feedback_suspect=self._suspect,
                                                slave_insecure=self.link.slave_insecure,
                                                notices=self.notices[-1:], refusals=self.link.refusals))
            deadline += self.period
            wait = deadline - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            elif wait < -self.period:
                self.stats.overruns += 1
                deadline = time.monotonic()
        return self.stats
