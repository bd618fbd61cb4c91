"""The plant imports no controller: the simulated world and the emulators load no module of
``slave``, ``master`` or ``shared.models`` (checked in a fresh interpreter), and every plant
module's own imports stay inside ``shared`` and the plant."""
from __future__ import annotations

import ast
import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import sim

ROOT = Path(__file__).resolve().parents[1]
FORBIDDEN = ("slave", "master", "shared.models")


def _forbidden(name: str) -> bool:
    return any(name == f or name.startswith(f + ".") for f in FORBIDDEN)


def test_importing_the_world_and_the_emulators_loads_no_controller_module():
    code = ("import json, sys\n"
            f"for m in {list(sim.PLANT)!r}:\n"
            "    __import__(m)\n"
            "print(json.dumps(sorted(sys.modules)))\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    loaded = json.loads(out.stdout)
    assert "sim.world" in loaded and "sim.emulators.netft" in loaded and "sim.emulators.video" in loaded
    bad = [m for m in loaded if _forbidden(m)]
    assert bad == [], f"the plant pulled in {bad}"


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    names: set[str] = set()
    for node in ast.walk(tree):   # function-level (lazy) imports count too
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module)
    return names


def test_every_plant_module_imports_only_shared_and_the_plant():
    plant = set(sim.PLANT)
    for name in sim.PLANT:
        spec = importlib.util.find_spec(name)
        assert spec is not None and spec.origin, name
        for imported in _imports(Path(spec.origin)):
            top = imported.split(".")[0]
            if top == "sim":
                assert imported in plant, f"{name} imports the harness module {imported}"
            else:
                assert not _forbidden(imported), f"{name} imports {imported}"


def test_the_plant_and_harness_lists_cover_the_sim_package():
    listed = set(sim.PLANT) | set(sim.HARNESS)
    for path in (ROOT / "sim").rglob("*.py"):
        rel = path.relative_to(ROOT).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts.pop()
        name = ".".join(parts)
        if name == "sim":
            continue
        assert any(name == m or name.startswith(m + ".") for m in listed), f"{name}: neither plant nor harness"
