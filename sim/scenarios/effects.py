"""The bench variants' departures from the default bench, in named groups that can be switched
off one at a time: to find which of a variant's effects costs the slave a figure.

Each group names the bench keys (``sim.config``) that make one effect; switched off, those keys
take the default bench's values (where every effect the slave does not model is off). A group is
*on* in a variant when any of its keys differs from the default there. The variant's other
differences (its catheter: stiffness, curvature profile, diameter) are what the variant is and
stay.
"""
from __future__ import annotations

from typing import Any

from sim.config import differences, load_bench

EFFECTS: dict[str, tuple[str, ...]] = {
    "wire_hysteresis": ("actuation.wire_hysteresis_mm", "actuation.wire_hysteresis_travel_mm"),
    "sheath_stick_slip": ("actuation.sheath_static_ratio", "actuation.sheath_elements"),
    "wear_drift": ("actuation.wear_slack_mm_per_m", "actuation.wear_age_m"),
    "play_friction": ("actuation.play_base_mm", "actuation.play_tip_mm", "actuation.sheath_play_mm",
                      "actuation.wire_friction"),
    "soft_tissue": ("tissue.model",),
    "side_contact": ("tissue.side_contact",),
    "out_of_plane": ("camera.out_of_plane_deg",),
    "thermal_drift": ("force_sensor.thermal_drift_n", "force_sensor.thermal_tau_s"),
}
"""Effect → the bench keys that make it (``play_friction``: the worn catheter's wider wire and
sheath plays and higher capstan friction than the Table 6.1 fit)."""


def effects_on(bench: str) -> list[str]:
    """The effect groups of :data:`EFFECTS` on in the named bench (none in ``default``)."""
    diff = differences(load_bench(bench), load_bench("default"))
    return [name for name, keys in EFFECTS.items() if any(k in diff for k in keys)]


def effect_off(effect: str) -> dict[str, Any]:
    """Dotted-key bench overrides that switch ``effect`` off (its keys at the default bench's
    values); ValueError names an unknown effect."""
    if effect not in EFFECTS:
        raise ValueError(f"effect {effect!r}: unknown (known: {', '.join(EFFECTS)})")
    default = load_bench("default").to_dict()
    out = {}
    for key in EFFECTS[effect]:
        section, name = key.split(".", 1)
        out[key] = default[section][name]
    return out
