"""The reproduction's output: ``results.json`` (the rows and their summary) and ``report.md``
(each thesis item's rows as a table, thesis beside measured, then its figures)."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from sim.reproduce.context import Context, Figure
from sim.reproduce.rows import summary

TITLES = {
    "table-2.1": "Table 2.1 — beam approaches and FEM against the bench's tip poses (§2.4)",
    "table-3.2": "Table 3.2 — the catheter PRB 3R from the §3.4 parameter search",
    "sec-3.5.3": "§3.5.3 — contact force from the tip angle and the handle",
    "eq-4.3": "Eq 4.3 — handle displacement → free tip angle",
    "fig-4.10": "Fig. 4.10 — force regulation, measured feedback; §4.5.1 contact detection",
    "fig-4.11": "Fig. 4.11 — force regulation, strain-sensor feedback",
    "fig-4.16": "Fig. 4.16 — force regulation, visual feedback",
    "table-5.2": "Table 5.2 — free-space kinematic models",
    "table-5.3": "Table 5.3 — force-range confusion, catheter 1",
    "table-5.4": "Table 5.4 — force-range confusion, catheter 2",
    "sec-5.5.3": "§5.5.3 — where to place a shape sensor",
    "table-6.1": "Table 6.1 — frequency response",
    "fig-6.11": "Fig. 6.11 — tip-angle tracking with eq 6.1",
    "eq-6.3": "Table 6.2 — FTI gain of motion synchronisation (Figs 6.14, 6.16)",
    "fig-6.16": "Figs 6.15-6.16 — tissue frequency step",
    "fig-6.17": "Figs 6.17-6.18 — force estimation on moving tissue",
    "beyond": "Beyond the thesis",
}


def write(out: Path, rows: list[dict], ctx: Context, wall_s: float, quick: bool) -> dict[str, Any]:
    """Write ``results.json`` and ``report.md`` into ``out``; returns the results document."""
    doc = {"format": "catheter-reproduce-results", "version": 1, "quick": quick, "wall_s": round(wall_s, 1),
           "summary": summary(rows), "timing_s": dict(ctx.timing), "rows": rows}
    drawn = {f.item for f in ctx.figures}
    for group in dict.fromkeys(group_of(r["id"]) for r in rows):
        if group not in drawn:
            figure = comparison_figure(out, group, [r for r in rows if group_of(r["id"]) == group])
            if figure is not None:
                ctx.figures.append(figure)
    (out / "results.json").write_text(json.dumps(doc, indent=1, allow_nan=False) + "\n")
    (out / "report.md").write_text(markdown(doc, ctx))
    return doc


def comparison_figure(out: Path, group: str, rows: list[dict]) -> Figure | None:
    """Thesis beside measured for the rows of one item that have both, one panel per unit;
    None when no row has both."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    both = [r for r in rows if r["thesis"] is not None and r["measured"] is not None]
    if not both:
        return None
    units = list(dict.fromkeys(r["unit"] for r in both))
    fig, axes = plt.subplots(1, len(units), figsize=(4.2 * len(units), 3.2), squeeze=False)
    for ax, unit in zip(axes[0], units):
        rs = [r for r in both if r["unit"] == unit]
        x = range(len(rs))
        ax.bar([i - 0.2 for i in x], [r["thesis"] for r in rs], 0.4, label="thesis")
        ax.bar([i + 0.2 for i in x], [r["measured"] for r in rs], 0.4, label="simulated bench")
        ax.set_xticks(list(x), ["/".join(r["id"].split("/")[1:]) for r in rs], rotation=25, ha="right", fontsize=6)
        ax.set_ylabel(unit or "value")
    axes[0][0].legend(fontsize=7)
    fig.suptitle(TITLES.get(group, group), fontsize=9)
    fig.tight_layout()
    name = f"{group.replace('/', '-')}.png"
    fig.savefig(out / name, dpi=90)
    plt.close(fig)
    return Figure(name, f"{TITLES.get(group, group)}: thesis beside the simulated bench", group)


def _num(v: float | None) -> str:
    if v is None:
        return "—"
    if v == 0 or 1e-3 <= abs(v) < 1e4:
        return f"{v:.4g}"
    return f"{v:.3g}"


def _tol(t: dict) -> str:
    if "min" in t and "max" in t:
        return f"{_num(t['min'])} … {_num(t['max'])}"
    return f"≥ {_num(t['min'])}" if "min" in t else f"≤ {_num(t['max'])}"


def group_of(row_id: str) -> str:
    return row_id.split("/")[0]


def markdown(doc: dict, ctx: Context) -> str:
    """The report: summary, then per thesis item a table (thesis | measured | tolerance | pass)
    and the item's figures."""
    rows, s = doc["rows"], doc["summary"]
    lines = ["# The thesis on the simulated bench", "",
             "Khoshnam Tehrani 2014, *Modeling and Control of Steerable Ablation Catheters*: its tables and key "
             "figures re-run on the simulated bench by `catheter-sim reproduce"
             + (" --quick" if doc["quick"] else "") + "`. Thesis values come from the project's data file "
             "(`shared/reference/thesis_tables.json`). A row passes when its measured value lies within its "
             "tolerance; *fitted* rows are numbers the bench was fitted to, so they agree by construction "
             "and validate nothing. Each row's command measures it on its own.", "",
             f"**{s['passed']} of {s['rows']} rows pass**, {s['failed']} fail ({s['unmeasured']} not measured); "
             f"{s['fitted']} rows are fitted. Wall time {doc['wall_s']:.0f} s.", "",
             "| item | rows | pass | fail | fitted |", "|---|---|---|---|---|"]
    groups: dict[str, list[dict]] = {}
    for r in rows:
        groups.setdefault(group_of(r["id"]), []).append(r)
    for g, rs in groups.items():
        lines.append(f"| {g} | {len(rs)} | {sum(r['pass'] for r in rs)} | {sum(not r['pass'] for r in rs)} | "
                     f"{sum(r['fitted'] for r in rs)} |")
    lines.append("")
    figures: dict[str, list] = {}
    for f in ctx.figures:
        figures.setdefault(f.item, []).append(f)
    for g, rs in groups.items():
        lines += [f"## {TITLES.get(g, g)}", "",
                  "| id | what | thesis | measured | unit | tolerance | pass | fitted |",
                  "|---|---|---|---|---|---|---|---|"]
        for r in rs:
            mark = "✅" if r["pass"] else "❌"
            lines.append(f"| `{r['id']}` | {r['what']} | {_num(r['thesis'])} | {_num(r['measured'])} | {r['unit']} | "
                         f"{_tol(r['tolerance'])} | {mark} | {'fitted' if r['fitted'] else ''} |")
        lines.append("")
        for r in rs:
            lines.append(f"- `{r['id']}`: tolerance — {r['reason']}." + (f" *{r['note']}*" if r.get("note") else "")
                         + f" Command: `{r['command']}`")
        lines.append("")
        for f in figures.get(g, []):
            lines += [f"![{f.caption}]({f.name})", "", f"*{f.caption}*", ""]
    failing = [r for r in rows if not r["pass"]]
    if failing:
        lines += ["## Failing rows", ""]
        for r in failing:
            why = r.get("note") or (f"measured {_num(r['measured'])} {r['unit']} outside {_tol(r['tolerance'])}")
            lines.append(f"- `{r['id']}`: {why}")
        lines.append("")
    return "\n".join(lines)


__all__ = ["write", "markdown"]
