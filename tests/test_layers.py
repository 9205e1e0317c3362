"""The import rule, checked: folders are layers and imports point down only.

``schemas`` is the vocabulary (pydantic only), ``planner_core`` the pure algorithms (no network, files or
viewers), ``service`` the shell. Inside each, the layers below are listed bottom-up; a module may import its
own layer and the ones below it, never one above (nor a sibling that is not a layer below).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# Bottom-up layers: the first dotted prefix that matches names a module's layer.
LAYERS = {
    "schemas": [["schemas"]],
    "planner_core": [
        ["planner_core.kernels_jit", "planner_core.kernels_mesh"],
        ["planner_core.kernels_newton"],
        ["planner_core.kernels"],
        ["planner_core.world"],
        ["planner_core.roadmap", "planner_core.optimisation"],
        ["planner_core.planner", "planner_core.optima"],
        ["planner_core.living"],
    ],
    "service": [
        ["service.scenes", "service.wire"],
        ["service.recording", "service.views"],
        ["service.server", "service.client", "service.simulated_robot"],
        ["service.replay"],
        ["service.bench"],
        ["service.cli"],
    ],
}
TOP = {"schemas": set(), "planner_core": {"schemas"}, "service": {"schemas", "planner_core"}}
FORBIDDEN_IN_CORE = {"zenoh", "mcap", "rerun", "matplotlib", "tqdm", "socket", "subprocess"}


def modules() -> list[tuple[str, Path]]:
    out = []
    for top in LAYERS:
        for path in sorted((ROOT / top).rglob("*.py")):
            rel = path.relative_to(ROOT).with_suffix("")
            parts = list(rel.parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out.append((".".join(parts), path))
    return out


def imports_of(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
            found.update(f"{node.module}.{a.name}" for a in node.names)
    return found


def layer_of(name: str) -> tuple[str, int, str] | None:
    top = name.split(".")[0]
    for rank, group in enumerate(LAYERS.get(top, [])):
        for prefix in group:
            if name == prefix or name.startswith(prefix + "."):
                return top, rank, prefix
    return None


MODULES = modules()


def test_every_module_has_a_layer() -> None:
    lost = [name for name, _ in MODULES if name not in LAYERS and layer_of(name) is None
            and name not in {"service.data", "service.cli.__main__"} and not name.startswith("service.data")]
    assert lost == [], f"modules outside every layer (add them to LAYERS): {lost}"


@pytest.mark.parametrize("name,path", MODULES, ids=[m for m, _ in MODULES])
def test_imports_point_down(name: str, path: Path) -> None:
    top = name.split(".")[0]
    me = layer_of(name)
    bad = []
    for imported in imports_of(path):
        other_top = imported.split(".")[0]
        if other_top in LAYERS and other_top != top:
            if other_top not in TOP[top]:
                bad.append(f"{imported} (the {top} layer never imports {other_top})")
            continue
        if top == "planner_core" and other_top in FORBIDDEN_IN_CORE:
            bad.append(f"{imported} (the core does no I/O and draws nothing)")
        if other_top != top or me is None:
            continue
        it = layer_of(imported)
        if it is None or it[2] == me[2]:
            continue
        if it[1] > me[1]:
            bad.append(f"{imported} (layer {it[2]} is above {me[2]})")
        elif it[1] == me[1]:  # siblings in one layer are parallel, not stacked
            bad.append(f"{imported} (a sibling of {me[2]}, not a layer below it)")
    assert bad == [], f"{name} imports upwards or sideways: {bad}"


def test_the_rule_can_fail(tmp_path: Path) -> None:
    """The checker itself: an upward import is caught."""
    bad = tmp_path / "m.py"
    bad.write_text("from service.server.daemon import serve\nimport zenoh\n")
    found = imports_of(bad)
    assert "service.server.daemon" in found and "zenoh" in found
    assert layer_of("service.server.daemon")[1] > layer_of("service.wire.codec")[1]
