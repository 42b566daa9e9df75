"""Layout and layering: namespaced packages, a light core, one-way imports."""

import ast
import subprocess
import sys
from pathlib import Path

import tomllib

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("torch", "transformers", "open3d", "cv2", "accelerate", "peft")


def test_import_egotraj_data_stays_light():
    code = ("import sys, egotraj_data, egotraj_data.metrics, egotraj_data.geometry, egotraj_data.schema;"
            f"print([m for m in {HEAVY!r} if m in sys.modules])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_tokenizer_import_does_not_pull_torch():
    code = f"import sys, egotraj_models; print([m for m in {HEAVY!r} if m in sys.modules])"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_core_never_imports_builders_or_models():
    for path in (ROOT / "egotraj_data").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else (
                [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            for n in names:
                assert not n.startswith(("egotraj_builders", "egotraj_models")), f"{path} imports {n}"


def test_every_package_folder_is_listed_in_pyproject():
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    dirs = {v: k for k, v in cfg["package-dir"].items() if v != "cards"}
    listed = set(cfg["packages"])
    for folder, pkg in dirs.items():
        for init in (ROOT / folder).rglob("__init__.py"):
            rel = init.parent.relative_to(ROOT / folder)
            name = ".".join([pkg, *rel.parts]) if rel.parts else pkg
            assert name in listed, f"{init.parent} is not in [tool.setuptools] packages as {name}"
    assert "builders" not in listed and "models" not in listed
