"""Zenoh key expressions of the wire contract, all under ``catheter/<id>/``."""
from __future__ import annotations

import re
from dataclasses import dataclass

DEFAULT_ID = "cath0"
_ID = re.compile(r"^[A-Za-z0-9_\-]{1,64}$")


@dataclass(frozen=True)
class Keys:
    """Every key of one catheter."""

    catheter_id: str = DEFAULT_ID

    def __post_init__(self) -> None:
        if not _ID.match(self.catheter_id):
            raise ValueError(f"catheter_id: must be 1-64 of [A-Za-z0-9_-], got {self.catheter_id!r}")

    @property
    def prefix(self) -> str:
        return f"catheter/{self.catheter_id}"

    def _k(self, tail: str) -> str:
        return f"{self.prefix}/{tail}"

    @property
    def servo(self) -> str: return self._k("master/servo")
    @property
    def command(self) -> str: return self._k("master/command")
    @property
    def measured(self) -> str: return self._k("slave/measured")
    @property
    def feedback(self) -> str: return self._k("slave/feedback")
    @property
    def shape(self) -> str: return self._k("slave/shape")
    @property
    def event(self) -> str: return self._k("slave/event")
    @property
    def config(self) -> str: return self._k("slave/config")
    @property
    def calibration(self) -> str: return self._k("slave/calibration")
    @property
    def measured_history(self) -> str: return self._k("slave/measured_history")
    @property
    def lease_request(self) -> str: return self._k("master/lease")
    @property
    def lease(self) -> str: return self._k("slave/lease")
    @property
    def alive_master(self) -> str: return self._k("alive/master")
    @property
    def alive_slave(self) -> str: return self._k("alive/slave")
    def alive_slave_session(self, zid: str) -> str:
        """The slave session's own liveliness token (``alive/slave/<zenoh session id>``, ``*`` for
        all): tells the master which session speaks for the catheter."""
        return f"{self.alive_slave}/{zid}"
    @property
    def master_all(self) -> str: return self._k("master/**")
    @property
    def slave_all(self) -> str: return self._k("slave/**")

    @staticmethod
    def id_of(key: str) -> str | None:
        """The catheter id in a key under ``catheter/<id>/`` (None for any other key)."""
        parts = str(key).split("/")
        return parts[1] if len(parts) >= 3 and parts[0] == "catheter" and _ID.match(parts[1]) else None

    def channel(self, key: str) -> str:
        """The short channel name of a key (``master/servo`` …)."""
        if not key.startswith(self.prefix + "/"):
            raise ValueError(f"key: {key!r} is not under {self.prefix}/")
        return key[len(self.prefix) + 1:]


ALL_ALIVE_SLAVES = "catheter/*/alive/slave"
"""Liveliness key expression that matches every slave's token (discovery)."""

CHANNEL_MESSAGE = {
    "master/servo": "servo", "master/command": "command", "slave/measured": "measured",
    "slave/feedback": "feedback", "slave/shape": "shape", "slave/event": "event",
    "master/lease": "lease_request", "slave/lease": "lease_reply",
}
"""Channel → message name in :data:`shared.contract.messages.SCHEMAS`."""
