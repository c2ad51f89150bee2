"""DESIGN rule: library code (sim, data, video, models, train, metrics, analysis) never
imports ``ppgail.stages``; data flows one way, entry points call the library."""

import ast
import importlib
import pkgutil
import sys
from pathlib import Path

import ppgail

LIBRARY = ("sim", "data", "video", "models", "train", "metrics", "analysis")
SRC = Path(ppgail.__file__).parent


def _imports(path: Path) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            out.add(node.module)
            out |= {f"{node.module}.{a.name}" for a in node.names}
    return out


def test_no_library_module_imports_stages():
    bad = []
    for pkg in LIBRARY:
        for path in sorted((SRC / pkg).rglob("*.py")):
            hits = sorted(m for m in _imports(path) if m == "ppgail.stages" or m.startswith("ppgail.stages."))
            if hits:
                bad.append(f"{path.relative_to(SRC)} imports {hits}")
    assert not bad, "library modules import ppgail.stages:\n" + "\n".join(bad)


def test_importing_every_library_module_loads_no_stage():
    for name in [m for m in list(sys.modules) if m.startswith("ppgail.stages")]:
        del sys.modules[name]
    for pkg in LIBRARY:
        mod = importlib.import_module(f"ppgail.{pkg}")
        for info in pkgutil.walk_packages(mod.__path__, f"ppgail.{pkg}."):
            importlib.import_module(info.name)
    loaded = sorted(m for m in sys.modules if m.startswith("ppgail.stages"))
    assert not loaded, f"importing the library loaded {loaded}"


def test_the_layering_check_sees_a_violation(tmp_path):
    f = tmp_path / "bad.py"
    f.write_text("from ppgail.stages import inputs\nimport ppgail.stages.tensors as t\n")
    assert {"ppgail.stages", "ppgail.stages.tensors"} <= _imports(f)
