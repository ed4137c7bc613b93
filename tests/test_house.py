"""The layout: library modules never import the CLI or argparse, no import circles, the package
root only re-exports, and every command's help and a default run work from outside the repository."""

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

from diffgait import cli

PKG = Path(__file__).resolve().parents[1] / "diffgait"


def _module_name(path: Path) -> str:
    rel = path.relative_to(PKG.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _imports(path: Path) -> set[str]:
    """Every module ``path`` imports (module level or inside functions), as dotted names."""
    tree = ast.parse(path.read_text())
    me = _module_name(path)
    package = me if path.name == "__init__.py" else me.rpartition(".")[0]
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(package.split(".")[: len(package.split(".")) - node.level + 1] + ([base] if base else []))
            subs = [f"{base}.{a.name}" for a in node.names if f"{base}.{a.name}" in MODULE_NAMES]
            # "from diffgait import chain" imports the module diffgait.chain; "from diffgait.x import f", diffgait.x
            out.update(subs if subs else [base])
    return out


MODULE_NAMES = {_module_name(p) for p in PKG.rglob("*.py")}
MODULES = {_module_name(p): p for p in PKG.rglob("*.py")}
GRAPH = {m: {i for i in _imports(p) if i in MODULES and i != m} for m, p in MODULES.items()}


def test_library_modules_never_import_the_cli_or_argparse():
    offenders = []
    for name, path in MODULES.items():
        if name.startswith("diffgait.cli") or name == "diffgait.__main__":
            continue
        imports = _imports(path)
        if "argparse" in imports or any(i == "diffgait.cli" or i.startswith("diffgait.cli.") for i in imports):
            offenders.append(name)
    assert offenders == []


def test_no_import_circles():
    """Depth-first search of the import graph (lazy imports inside functions count too)."""
    root = "diffgait"
    state, stack, cycles = {}, [], []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for n in sorted(GRAPH[m]):
            if n == root:  # importing the package root (for its re-exports) is not an edge of the layout
                continue
            if state.get(n) == 1:
                cycles.append(stack[stack.index(n):] + [n])
            elif n not in state:
                visit(n)
        stack.pop()
        state[m] = 2

    for m in sorted(GRAPH):
        if m not in state and m != root:
            visit(m)
    assert cycles == []


def test_the_package_root_only_re_exports():
    """The root holds a table of names and the two PEP 562 hooks that import them on first use."""
    tree = ast.parse((PKG / "__init__.py").read_text())
    for node in tree.body:
        assert isinstance(node, (ast.Import, ast.Expr, ast.Assign, ast.FunctionDef)), ast.dump(node)[:80]
        if isinstance(node, ast.Assign):
            assert [t.id for t in node.targets][0] in ("__version__", "_EXPORTS", "_WHERE", "__all__")
        if isinstance(node, ast.FunctionDef):
            assert node.name in ("__getattr__", "__dir__")
    import diffgait

    for name in diffgait.__all__:  # every re-exported name resolves, to what its module defines
        value = getattr(diffgait, name)
        if name in diffgait._WHERE:
            module, attr = diffgait._WHERE[name]
            assert value is getattr(sys.modules[module], attr)
    with pytest.raises(AttributeError, match="no attribute 'no_such_name'"):
        diffgait.no_such_name


def test_importing_the_package_root_loads_nothing_heavy():
    code = "import sys, diffgait; print(sorted(m for m in sys.modules if m.split('.')[0] in ('jax', 'diffgait')))"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "['diffgait']"


def test_every_command_module_has_register_and_run():
    for module in cli.COMMANDS:
        assert callable(module.register) and callable(module.run), module.__name__


DEFAULT_RUNS = {
    "gait": ["--preset", "manta"],
    "animate": ["--preset", "paper-serial", "--frames", "4", "--out", "a.gif"],
    "export": ["--preset", "knifefish8", "--check"],
    "evaluate": ["--preset", "paper-serial"],
    "optimize": ["--steps", "5", "--starts", "1", "--quiet"],
    "sweep": ["--preset", "knifefish8", "--grid", "m=0.5:2:3", "--objective", "rms_angle"],
    "fit": ["lamprey"],
    "robot": ["check", "knifefish8"],
    "schedule": ["plan.toml"],
    "plan": ["task.toml", "--steps", "2", "--starts", "1"],
    "simulate": ["--preset", "carangiform4", "--seconds", "12"],
    "calibrate": ["--template", "--preset", "carangiform4"],
    "suggest": ["--preset", "knifefish8", "--n", "3"],
    "command-map": ["--preset", "carangiform4", "--speeds", "3", "--turn-rates", "3", "--frequencies", "2",
                    "--out", "map.h"],
}


def test_every_command_has_a_default_run_in_this_test():
    assert set(DEFAULT_RUNS) == {m.__name__.rsplit(".", 1)[1].replace("_", "-") for m in cli.COMMANDS}


@pytest.mark.slow
def test_every_command_s_help_from_outside_the_repository(tmp_path):
    """``python -m diffgait --version``, then every command's ``--help`` in one process, run
    from a folder with nothing of the repository in it."""
    r = subprocess.run([sys.executable, "-m", "diffgait", "--version"], cwd=tmp_path, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0 and r.stdout.startswith("diffgait "), r.stderr
    code = ("import sys\nfrom diffgait.cli import main\nfor c in sys.argv[1:]:\n    try:\n        main([c, '--help'])\n"
            "    except SystemExit as e:\n        assert e.code == 0, (c, e.code)\n")
    r = subprocess.run([sys.executable, "-c", code, *sorted(DEFAULT_RUNS)], cwd=tmp_path, capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    for command in DEFAULT_RUNS:
        assert "usage: diffgait " + command in r.stdout, command


@pytest.mark.slow
@pytest.mark.parametrize("command", sorted(DEFAULT_RUNS))
def test_a_default_run_from_outside_the_repository(command, tmp_path):
    env = dict(os.environ)  # the run's shared compilation cache (conftest)
    (tmp_path / "plan.toml").write_text('robot = "manta"\n[[segment]]\nduration_s = 4\n[[segment]]\nduration_s = 3\n'
                                        'backward = true\n')
    (tmp_path / "task.toml").write_text('robot = "carangiform4"\nsegments = 1\n[[waypoint]]\nx_mm = 100\ny_mm = 0\n')
    r = subprocess.run([sys.executable, "-m", "diffgait", command, *DEFAULT_RUNS[command]], cwd=tmp_path, env=env,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr
