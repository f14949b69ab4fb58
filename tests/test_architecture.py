"""Package boundaries: the import arrows of docs/architecture hold, and packaging lists every package."""
from __future__ import annotations

import ast
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def _modules(folder: str):
    return [p for p in (ROOT / folder).rglob("*.py") if "_pb" not in p.parts]


def test_data_never_imports_model_or_cli():
    for path in _modules("phypush_data"):
        bad = {n for n in _imports(path) if n.split(".")[0] in ("phypush_model", "phypush_cli")}
        assert not bad, f"{path.relative_to(ROOT)} imports {bad}"


def test_model_uses_only_public_data_api():
    for path in _modules("phypush_model"):
        for name in _imports(path):
            if name.startswith("phypush_data"):
                assert path.name == "data.py" or name in ("phypush_data", "phypush_data.errors"), (
                    f"{path.relative_to(ROOT)} imports {name}; go through phypush_model/data.py")


def test_mujoco_only_under_sim_and_dataset_is_light():
    for path in _modules("phypush_data"):
        names = {n.split(".")[0] for n in _imports(path)}
        rel = path.relative_to(ROOT / "phypush_data")
        if "mujoco" in names:
            assert rel.parts[0] == "sim", f"{rel} imports mujoco"
        if rel.parts[0] == "dataset":
            internal = {n for n in _imports(path) if n.startswith("phypush_data.")}
            assert not {n for n in internal if n.split(".")[1] in ("recording", "sim", "real", "convert")}, rel


def test_import_phypush_data_is_light():
    code = ("import sys, phypush_data; heavy = [m for m in ('torch', 'mujoco', 'rerun') if m in sys.modules];"
            "print(heavy); sys.exit(1 if heavy else 0)")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr


def test_pyproject_lists_every_package():
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = set()
    for top in ("phypush_data", "phypush_model"):
        for init in (ROOT / top).rglob("__init__.py"):
            found.add(".".join(init.parent.relative_to(ROOT).parts))
    found.add("phypush_cli")
    assert found == listed, f"missing from pyproject: {found - listed}; stale: {listed - found}"


def test_robot_model_and_window_rule_sit_below_their_users():
    """robot/ (kinematics, controller law, profiles) and window.py are shared by sim, real, replay,
    convert, calibrate and the model, so they import none of them (and no MuJoCo)."""
    users = ("sim", "real", "replay", "convert", "calibrate", "dataset", "recording", "export")
    for path in [*_modules("phypush_data/robot"), ROOT / "phypush_data" / "window.py"]:
        names = _imports(path)
        assert "mujoco" not in {n.split(".")[0] for n in names}, path
        internal = {n.split(".")[1] for n in names if n.startswith("phypush_data.")}
        assert not internal & set(users), f"{path.relative_to(ROOT)} imports {internal & set(users)}"
