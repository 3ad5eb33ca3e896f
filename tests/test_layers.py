"""The layers import one way: pure modules <- scene/ <- app/ <- operators, panels, bench, tools.

Read from the source with ast (every import, at module level or inside a function), so the test
needs no Blender and fails on the import itself, not on whatever it would break later.
"""

import ast
from pathlib import Path

from conftest import ROOT

LIBRARY = ROOT / "thermal_addon"
BLENDER_MODULES = ("bpy", "mathutils", "bpy_extras", "addon_utils")
DOORS = ("operators", "panels")


def _module_name(path: Path, root: Path = ROOT) -> str:
    rel = path.relative_to(root).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _exists(module: str, root: Path = ROOT) -> bool:
    base = root.joinpath(*module.split("."))
    return base.with_suffix(".py").is_file() or (base / "__init__.py").is_file()


def imports_of(path: Path, root: Path = ROOT) -> set[str]:
    """Every module this file imports, as a dotted name relative to the repository root
    (`thermal_addon.scene.bake`), or the top-level name of an outside package (`bpy`)."""
    name = _module_name(path, root)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level == 0:
                base = node.module
            else:
                parts = package.split(".")
                anchor = parts[: len(parts) - (node.level - 1)]
                base = ".".join(anchor + ([node.module] if node.module else []))
            for alias in node.names:
                sub = f"{base}.{alias.name}"
                found.add(sub if _exists(sub, root) else base)
    return found


def _library_files(root: Path = ROOT):
    return sorted(p for p in (root / "thermal_addon").rglob("*.py") if "__pycache__" not in p.parts)


def _layer(module: str) -> str:
    parts = module.split(".")
    if parts[0] in DOORS:
        return "door"
    if parts[0] != "thermal_addon":
        return "outside"
    if len(parts) > 1 and parts[1] in ("scene", "app"):
        return parts[1]
    return "pure"


# what each layer may not import
FORBIDDEN = {"pure": ("scene", "app", "door", "blender"), "scene": ("app", "door"), "app": ("door",)}


def _kind(module: str) -> str:
    return "blender" if module.split(".")[0] in BLENDER_MODULES else _layer(module)


def upward_imports(root: Path = ROOT) -> list[str]:
    wrong = []
    for path in _library_files(root):
        me = _module_name(path, root)
        if me == "thermal_addon.__main__":  # `python -m thermal_addon`: a front door to app.cli
            continue
        for target in sorted(imports_of(path, root)):
            if _kind(target) in FORBIDDEN.get(_layer(me), ()):
                wrong.append(f"{me} imports {target}")
    return wrong


def import_cycles(root: Path = ROOT) -> list[str]:
    graph = {_module_name(p, root): {t for t in imports_of(p, root) if t.startswith("thermal_addon")}
             for p in _library_files(root)}
    state, cycles = {}, []

    def visit(node, stack):
        state[node] = "open"
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == "open":
                cycles.append(" -> ".join(stack[stack.index(nxt):] + [nxt]))
            elif nxt not in state:
                visit(nxt, stack + [nxt])
        state[node] = "done"

    for node in sorted(graph):
        if node not in state:
            visit(node, [node])
    return cycles


def test_no_module_imports_a_layer_above_it():
    wrong = upward_imports()
    assert not wrong, "upward imports:\n" + "\n".join(wrong)


def test_the_library_import_graph_has_no_cycle():
    cycles = import_cycles()
    assert not cycles, "import cycles:\n" + "\n".join(cycles)


def test_the_checker_finds_what_the_old_tree_had(tmp_path):
    """A made-up library with the faults the old tree had: the scene layer importing the CLI
    inside a function, a pure module importing bpy and the scene, and a circle through them."""
    lib = tmp_path / "thermal_addon"
    (lib / "scene").mkdir(parents=True)
    (lib / "app").mkdir()
    for init in (lib, lib / "scene", lib / "app"):
        (init / "__init__.py").write_text("")
    (lib / "pipeline.py").write_text("def run():\n    import bpy\n    from .scene.registration import go\n")
    (lib / "scene" / "registration.py").write_text("def go():\n    from ..app.cli import main\n"
                                                   "    from ..pipeline import run\n")
    (lib / "app" / "cli.py").write_text("from ..scene import registration\n")
    assert upward_imports(tmp_path) == [
        "thermal_addon.pipeline imports bpy",
        "thermal_addon.pipeline imports thermal_addon.scene.registration",
        "thermal_addon.scene.registration imports thermal_addon.app.cli",
    ]
    found = {frozenset(cycle.split(" -> ")) for cycle in import_cycles(tmp_path)}
    assert found == {frozenset({"thermal_addon.app.cli", "thermal_addon.scene.registration"}),
                     frozenset({"thermal_addon.pipeline", "thermal_addon.scene.registration"})}


def test_the_checker_sees_function_level_and_relative_imports(tmp_path):
    """The reader itself, on the two kinds of import the old circle was made of."""
    scene_module = LIBRARY / "scene" / "point_profile.py"
    assert "thermal_addon.scene.projectors" in imports_of(scene_module)
    registration = imports_of(LIBRARY / "scene" / "registration.py")
    assert "thermal_addon.scene.properties" in registration and "bpy" in registration
    assert _kind("thermal_addon.app.cli") == "app" and _kind("mathutils") == "blender"
    assert _layer("thermal_addon.survey.schema") == "pure" and _layer("operators.bake_texture") == "door"


def stage_order(readme: Path = ROOT / "README.md") -> list[str]:
    """The stages of the pure core, lowest first, as README's Layout section writes them."""
    line = next(ln for ln in readme.read_text().splitlines() if ln.strip().startswith("Stages, lowest first:"))
    return [name.strip() for name in line.split(":", 1)[1].split(",")]


def _stage(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if parts[0] == "thermal_addon" and len(parts) > 1 and _layer(module) == "pure" else None


def stage_violations(root: Path = ROOT, order: list[str] | None = None) -> list[str]:
    """Each pure module lives in a stage package, and imports only its own stage and those below."""
    order = order or stage_order()
    rank = {name: i for i, name in enumerate(order)}
    wrong = []
    for path in _library_files(root):
        me = _module_name(path, root)
        if _layer(me) != "pure" or me in ("thermal_addon", "thermal_addon.__main__"):
            continue
        mine = _stage(me)
        if mine not in rank:
            wrong.append(f"{me} is in no stage package of {order}")
            continue
        for target in sorted(imports_of(path, root)):
            theirs = _stage(target)
            if _layer(target) == "pure" and target.startswith("thermal_addon") and theirs not in rank:
                wrong.append(f"{me} imports {target}, which is in no stage")
            elif theirs is not None and rank[theirs] > rank[mine]:
                wrong.append(f"{me} imports {target}: stage {theirs} is above {mine}")
    return wrong


def test_each_stage_imports_only_the_stages_below_it():
    order = stage_order()
    packages = sorted(p.name for p in LIBRARY.iterdir() if (p / "__init__.py").is_file()
                      and p.name not in ("scene", "app"))
    assert sorted(order) == packages, "README's stage line and the packages differ"
    for name in order:  # each package says what it holds
        doc = ast.get_docstring(ast.parse((LIBRARY / name / "__init__.py").read_text()))
        assert doc and len(doc) > 40, f"thermal_addon/{name}/__init__.py needs a docstring"
    wrong = stage_violations(ROOT, order)
    assert not wrong, "stage imports running up:\n" + "\n".join(wrong)


def test_the_stage_checker_finds_an_import_up_and_a_module_outside_the_stages(tmp_path):
    lib = tmp_path / "thermal_addon"
    for sub in ("", "base", "camera"):
        (lib / sub).mkdir(parents=True, exist_ok=True)
        (lib / sub / "__init__.py").write_text('"""x"""\n')
    (lib / "base" / "errors.py").write_text("def f():\n    from ..camera.models import Camera\n")
    (lib / "camera" / "models.py").write_text("from ..base import errors\n")
    (lib / "loose.py").write_text("from .base import errors\n")
    assert stage_violations(tmp_path, ["base", "camera"]) == [
        "thermal_addon.base.errors imports thermal_addon.camera.models: stage camera is above base",
        "thermal_addon.loose is in no stage package of ['base', 'camera']",
    ]
