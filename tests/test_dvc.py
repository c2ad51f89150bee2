"""dvc.yaml declares what each stage reads: the code it imports and the config it uses, so
`dvc repro` never skips a stage whose code changed."""

import ast
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
SRC = REPO / "src"
RESOLVERS = ("ppgail.stages.inputs", "ppgail.stages.expert_tracks")


def _stages() -> dict:
    return yaml.safe_load((REPO / "dvc.yaml").read_text())["stages"]


def _module_file(name: str) -> Path | None:
    rel = Path(*name.split("."))
    for cand in (SRC / rel.with_suffix(".py"), SRC / rel / "__init__.py"):
        if cand.exists():
            return cand
    return None


def _imports(path: Path, package: str) -> set[str]:
    """ppgail modules imported anywhere in ``path`` (function-level imports included)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.startswith("ppgail")}
        elif isinstance(node, ast.ImportFrom):
            mod = node.module or ""
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                mod = ".".join([*base, mod] if mod else base)
            if mod.startswith("ppgail"):
                out.add(mod)
                out |= {f"{mod}.{a.name}" for a in node.names if _module_file(f"{mod}.{a.name}")}
    return out


def closure(entry: str) -> set[Path]:
    """Files of every ppgail module ``entry`` reaches. Other stages are not followed (a
    stage reaches another only for an input that dvc.yaml lists as a dep), except the input
    resolvers ``ppgail.stages.inputs`` and ``ppgail.stages.expert_tracks``."""
    todo, seen = [entry], set()
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        f = _module_file(name)
        if f is None:
            continue
        parts = name.split(".")
        for k in range(1, len(parts)):  # parent packages run their __init__
            todo.append(".".join(parts[:k]))
        pkg = name if f.name == "__init__.py" else ".".join(parts[:-1])
        for m in _imports(f, pkg):
            if (m.startswith("ppgail.stages.") and m not in (entry, *RESOLVERS)):
                continue
            todo.append(m)
    files = {_module_file(n) for n in seen}
    return {f for f in files if f is not None}


def _entry(cmd: str) -> tuple[str, list[Path]]:
    if cmd.startswith("python train.py"):
        return "ppgail.stages.gail", [REPO / "train.py"]
    mod = cmd.split("-m", 1)[1].split()[0]
    return mod, []


def _covered(path: Path, deps: list[str]) -> bool:
    for d in deps:
        p = (REPO / d).resolve()
        if path.resolve() == p or p in path.resolve().parents:
            return True
    return False


@pytest.mark.parametrize("stage", sorted(_stages()))
def test_every_imported_module_is_a_dependency(stage):
    spec = _stages()[stage]
    deps = [d for d in spec["deps"]]
    entry, extra = _entry(spec["cmd"])
    files = closure(entry) | set(extra)
    missing = sorted(str(f.relative_to(REPO)) for f in files if not _covered(f, deps))
    assert not missing, f"dvc.yaml stage {stage!r} imports but does not depend on {missing}"
    for d in deps:
        assert (REPO / d).exists() or d.startswith("data/"), f"{stage}: dep {d} does not exist"


def test_every_stage_reads_its_config_files():
    stages = _stages()

    def declared(stage):
        s = stages[stage]
        params = [next(iter(p)) if isinstance(p, dict) else p for p in s.get("params", [])]
        return set(s["deps"]) | set(params)

    for stage in stages:
        assert {"conf/train.yaml", "conf/experiment/demo_video.yaml"} <= declared(stage), stage
    gail = declared("gail")
    for f in ("conf/stabiliser", "conf/discriminator/per_role.yaml", "conf/reward/mean.yaml",
              "conf/es/default.yaml", "conf/critic/default.yaml", "conf/policy/default.yaml"):
        assert f in gail, f
    assert "conf/encoder/default.yaml" in declared("encoder")
    assert {"conf/policy/default.yaml", "conf/bc/default.yaml"} <= declared("bc")
    assert "conf/windows/masked.yaml" in declared("tensors")
    assert "conf/evaluate/default.yaml" in declared("evaluate")


def _dvc(cwd, *args):
    env = dict(os.environ, DVC_NO_ANALYTICS="1", DVC_SITE_CACHE_DIR=str(cwd / ".dvc-site"))
    dvc = Path(sys.executable).with_name("dvc")
    return subprocess.run([str(dvc), *args], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=120)


def test_touching_an_imported_module_makes_dvc_status_report_the_stage(tmp_path):
    if not Path(sys.executable).with_name("dvc").exists():
        pytest.skip("dvc is not installed beside this python")
    repo = tmp_path / "repo"
    repo.mkdir()
    for item in ("dvc.yaml", "train.py"):
        shutil.copy(REPO / item, repo / item)
    shutil.copytree(REPO / "src", repo / "src", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(REPO / "conf", repo / "conf")
    stages = _stages()
    for spec in stages.values():  # stand-in outputs, so every stage can be committed
        for out in [*spec.get("outs", []), *[next(iter(m)) for m in spec.get("metrics", [])]]:
            p = repo / (out if isinstance(out, str) else next(iter(out)))
            p.parent.mkdir(parents=True, exist_ok=True)
            if p.suffix:
                p.write_text(f"stand-in for {p.name}\n")
            else:
                p.mkdir(exist_ok=True)
                (p / "x").write_text("x\n")
    assert _dvc(repo, "init", "--no-scm", "-q").returncode == 0
    commit = _dvc(repo, "commit", "-f", "-q")
    assert commit.returncode == 0, commit.stderr
    clean = _dvc(repo, "status")
    assert clean.returncode == 0 and "up to date" in clean.stdout, clean.stdout
    target = repo / "src/ppgail/metrics/swarm.py"
    target.write_text(target.read_text() + "\n# touched\n")
    out = _dvc(repo, "status").stdout
    reported = {line.split(":")[0].strip() for line in out.splitlines()
                if line and not line.startswith((" ", "\t"))}
    expect = {s for s, spec in stages.items()
              if REPO / "src/ppgail/metrics/swarm.py" in closure(_entry(spec["cmd"])[0])}
    assert {"gail", "evaluate"} <= expect
    assert reported == expect, out
