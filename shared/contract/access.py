"""Who may speak for which catheter: the access-control policy and the Zenoh rules it makes.

Per catheter id there are two sides. Only the catheter's *master* identity may publish under
``catheter/<id>/master/**`` and declare ``alive/master``; only its *slave* identity may publish
under ``catheter/<id>/slave/**``, declare ``alive/slave`` (and the slave's session token under
it), serve the slave's queryables and reply to queries on them. Everyone connected may
subscribe, query and watch liveliness. *Relays* (the routers between sites) may carry every
side's messages: a router checks the identities of the sessions it terminates, and the next
hop trusts the router's identity for what it forwards.

Queries: anyone may ask the slave's public queryables (``slave/config``, ``slave/calibration``);
any other query under ``slave/`` (the lease a master takes, anything that claims or changes
the slave) only the catheter's master.

An identity is a TLS certificate common name or a Zenoh user name (either matches). A side
that names nobody is open to the relays only: a slave's own session need not name the slave,
since no other session ever has to send it ``slave/*`` messages, and a master's need not name
the master.

The same policy goes to slaves, masters and routers (``--acl FILE`` and the ``--acl-*`` flags),
so one rules file describes a whole installation. The file is JSON::

    {"relays": {"cert_common_names": ["router-a"], "usernames": []},
     "catheters": {"cath0": {"master": {"cert_common_names": ["op0"]},
                             "slave": {"cert_common_names": ["slave0"]}}}}

:func:`zenoh_rules` is pure (policy → Zenoh's ``access_control`` block, which checks every
message on ingress; egress is open, what left a node was checked where it came in).
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from shared.contract.keys import Keys

_OWNED = ["put", "delete", "liveliness_token", "declare_queryable", "reply"]
"""Messages only a side's identity (or a relay) may send on its keys."""
_READS = ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"]
PUBLIC_QUERIES = ("slave/config", "slave/calibration")
"""Slave queryables anyone connected may ask; every other query under ``slave/`` (the lease,
anything that changes or claims the slave) is the catheter's master's."""


@dataclass(frozen=True)
class Identity:
    """Certificate common names and/or user names; any one of them matches."""

    cert_common_names: tuple[str, ...] = ()
    usernames: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        for name, values in (("cert_common_names", self.cert_common_names), ("usernames", self.usernames)):
            if isinstance(values, str) or not all(isinstance(v, str) and v for v in values):
                raise ValueError(f"acl {name}: a list of non-empty strings, got {values!r}")

    @property
    def named(self) -> bool:
        return bool(self.cert_common_names or self.usernames)

    def merged(self, other: "Identity") -> "Identity":
        return Identity(tuple(dict.fromkeys(self.cert_common_names + other.cert_common_names)),
                        tuple(dict.fromkeys(self.usernames + other.usernames)))

    @classmethod
    def from_dict(cls, d: Any, where: str) -> "Identity":
        if d is None:
            return cls()
        if not isinstance(d, dict) or set(d) - {"cert_common_names", "usernames"}:
            raise ValueError(f"acl {where}: expected {{\"cert_common_names\": [...], \"usernames\": [...]}}, got {d!r}")
        for name in ("cert_common_names", "usernames"):
            if not isinstance(d.get(name, []), list):
                raise ValueError(f"acl {where}.{name}: a list of names, got {d[name]!r}")
        try:
            return cls(tuple(d.get("cert_common_names") or ()), tuple(d.get("usernames") or ()))
        except (TypeError, ValueError) as exc:
            raise ValueError(f"acl {where}: {exc}") from None


@dataclass(frozen=True)
class CatheterAccess:
    master: Identity = Identity()
    slave: Identity = Identity()


@dataclass(frozen=True)
class AccessPolicy:
    """``catheters``: id → its identities; ``relays``: routers trusted to forward every side."""

    catheters: dict[str, CatheterAccess] = field(default_factory=dict)
    relays: Identity = Identity()

    def __post_init__(self) -> None:
        for cid in self.catheters:
            Keys(cid)  # the id is valid
        if not self.catheters:
            raise ValueError("acl: name at least one catheter")

    def with_catheter(self, cid: str, master: Identity = Identity(), slave: Identity = Identity(),
                      relays: Identity = Identity()) -> "AccessPolicy":
        """This policy with more identities for catheter ``cid`` (and more relays)."""
        cur = self.catheters.get(cid, CatheterAccess())
        cats = {**self.catheters, cid: CatheterAccess(cur.master.merged(master), cur.slave.merged(slave))}
        return AccessPolicy(cats, self.relays.merged(relays))

    @classmethod
    def from_dict(cls, d: Any) -> "AccessPolicy":
        if not isinstance(d, dict) or set(d) - {"catheters", "relays"}:
            raise ValueError("acl: expected {\"catheters\": {ID: {\"master\": ..., \"slave\": ...}}, \"relays\": ...}")
        cats = d.get("catheters") or {}
        if not isinstance(cats, dict):
            raise ValueError("acl catheters: expected an object of catheter id → identities")
        out = {}
        for cid, sides in cats.items():
            if not isinstance(sides, dict) or set(sides) - {"master", "slave"}:
                raise ValueError(f"acl catheters.{cid}: expected {{\"master\": ..., \"slave\": ...}}")
            out[cid] = CatheterAccess(Identity.from_dict(sides.get("master"), f"catheters.{cid}.master"),
                                      Identity.from_dict(sides.get("slave"), f"catheters.{cid}.slave"))
        return cls(out, Identity.from_dict(d.get("relays"), "relays"))

    @classmethod
    def load(cls, path: str) -> "AccessPolicy":
        p = Path(path)
        if not p.is_file():
            raise ValueError(f"acl: no such file {path!r}")
        try:
            d = json.loads(p.read_text())
        except json.JSONDecodeError as exc:
            raise ValueError(f"acl: {path!r} is not JSON ({exc.msg}, line {exc.lineno})") from None
        return cls.from_dict(d)


def _subjects(prefix: str, who: Identity) -> list[dict]:
    """One Zenoh subject per kind of name: a subject's properties must *all* match, and we want any."""
    out = []
    if who.cert_common_names:
        out.append({"id": f"{prefix}_cn", "cert_common_names": list(who.cert_common_names)})
    if who.usernames:
        out.append({"id": f"{prefix}_user", "usernames": list(who.usernames)})
    return out


def side_keys(keys: Keys, side: str) -> list[str]:
    """Key expressions a side owns: its channels, its liveliness token and tokens under it."""
    alive = keys.alive_master if side == "master" else keys.alive_slave
    return [keys.master_all if side == "master" else keys.slave_all, alive, f"{alive}/**"]


def zenoh_rules(policy: AccessPolicy) -> dict:
    """Zenoh's ``access_control`` block for ``policy`` (default deny)."""
    rules: list[dict] = [
        {"id": "reads", "messages": _READS, "flows": ["ingress", "egress"], "permission": "allow",
         "key_exprs": ["catheter/**", "@/**"]},
        {"id": "egress", "messages": [*_OWNED, "query"], "flows": ["egress"], "permission": "allow",
         "key_exprs": ["catheter/**", "@/**"]},
        {"id": "public_queries", "messages": ["query"], "flows": ["ingress"], "permission": "allow",
         "key_exprs": [*(f"catheter/*/{q}" for q in PUBLIC_QUERIES), "@/**"]},
        {"id": "admin_replies", "messages": ["reply"], "flows": ["ingress"], "permission": "allow",
         "key_exprs": ["@/**"]},
    ]
    subjects: list[dict] = [{"id": "anyone"}]
    policies: list[dict] = [{"id": "everyone_reads", "rules": ["reads", "egress", "public_queries", "admin_replies"],
                             "subjects": ["anyone"]}]
    relays = _subjects("relay", policy.relays)
    subjects += relays
    for cid in sorted(policy.catheters):
        access = policy.catheters[cid]
        keys = Keys(cid)
        for side in ("master", "slave"):
            own = _subjects(f"{cid}_{side}", getattr(access, side))
            subjects += own
            ids = [s["id"] for s in own + relays]
            if not ids:  # nobody may send this side's messages into this node
                continue
            rule_id = f"{cid}_{side}_owns"
            rules.append({"id": rule_id, "messages": _OWNED, "flows": ["ingress"], "permission": "allow",
                          "key_exprs": side_keys(keys, side)})
            own_rules = [rule_id]
            if side == "master":  # the master may ask the slave anything (its lease included)
                rules.append({"id": f"{cid}_master_asks", "messages": ["query"], "flows": ["ingress"],
                              "permission": "allow", "key_exprs": [keys.slave_all]})
                own_rules.append(f"{cid}_master_asks")
            policies.append({"id": f"{cid}_{side}_speaks", "rules": own_rules, "subjects": ids})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}
