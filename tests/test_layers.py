"""The house rules read off the sources themselves (AST): master_py's imports keep a stated layer
order and form no cycle, and no Python source spells a robot key (docs/design.md key space): each
is built by omnirt.keys from the schema's templates."""

from __future__ import annotations

import ast
import os
import subprocess
import re
from pathlib import Path

from omnirt.keys import TEMPLATES, template_of
from omnirt.security import ROLE_KEYS

from conftest import ROOT

PKG = ROOT / "master_py" / "omnirt"
GENERATED = {PKG / "keys.py", PKG / "messages.py"}
SOURCES = sorted({*PKG.rglob("*.py"), *(ROOT / "sim" / "omnisim").rglob("*.py"), *(ROOT / "bench").glob("*.py"),
                  *(ROOT / "schemas").glob("*.py")} - GENERATED)


def _docstrings(tree: ast.AST) -> set[int]:
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) and node.body:
            first = node.body[0]
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant):
                out.add(id(first.value))
    return out


def _strings(tree: ast.AST) -> list[tuple[int, str]]:
    """Every string constant and f-string (its holes as "{}") outside docstrings, with its line."""
    skip = _docstrings(tree)
    inner: set[int] = set()
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.JoinedStr):
            text = "".join(v.value if isinstance(v, ast.Constant) and isinstance(v.value, str) else "{}"
                           for v in node.values)
            inner.update(id(v) for v in node.values)
            out.append((node.lineno, text))
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in skip | inner:
            out.append((node.lineno, node.value))
    return out


def _key_patterns() -> list[tuple[str, re.Pattern[str]]]:
    """What a spelled key looks like: a template of two or more parts with each placeholder a value,
    "*" or a hole (anywhere in a string: a key behind a root), its literal leading parts
    ("clock/sync", "sim/wheel"), or a one-part template behind a root ("{}/odom", "omni/x/status")."""
    out = []
    for name, t in TEMPLATES.items():
        parts = t.split("/")
        seg = [r"[^/\s]+" if p.startswith("{") else re.escape(p) for p in parts]
        if len(parts) == 1:
            out.append((name, re.compile(rf"^([^/\s]*\{{\}}[^\s]*|[\w.-]+/[\w.-]+)/{seg[0]}$")))
            continue
        out.append((name, re.compile(rf"(^|[/^]){'/'.join(seg)}([/$]|$)")))
        lead = [p for p in parts[: next((i for i, p in enumerate(parts) if p.startswith("{")), len(parts))]]
        if 2 <= len(lead) < len(parts):
            out.append((name, re.compile(rf"(^|[/^]){'/'.join(map(re.escape, lead))}([/$]|$)")))
    return out


def _role_keys_node(tree: ast.AST) -> ast.AST | None:
    for node in ast.walk(tree):
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) and node.target.id == "ROLE_KEYS":
            return node.value
    return None


def test_noPythonSource_spellsARobotKey() -> None:
    patterns = _key_patterns()
    found = []
    for path in SOURCES:
        tree = ast.parse(path.read_text(encoding="utf-8"))
        role = _role_keys_node(tree)
        exempt = {id(n) for n in ast.walk(role)} if role is not None else set()  # checked below instead
        strings = [(line, s) for line, s in _strings(tree)]
        if exempt:
            nodes = {n.lineno for n in ast.walk(role) if isinstance(n, ast.Constant)}  # type: ignore[arg-type]
            strings = [(line, s) for line, s in strings if line not in nodes]
        for line, s in strings:
            for name, pat in patterns:
                if pat.search(s):
                    found.append(f"{path.relative_to(ROOT)}:{line}: {s!r} spells the key {name} "
                                 f"({TEMPLATES[name]}): build it with omnirt.keys")
                    break
    assert not found, "\n".join(found)


def test_theCheck_catchesTheWaysAKeyWasSpelled() -> None:
    """The rule above must see what the call sites used to write."""
    patterns = _key_patterns()

    def caught(src: str) -> bool:
        return any(p.search(s) for _, s in _strings(ast.parse(src)) for _, p in patterns)

    for src in ('k = "omni/bench/wheel/1/state"', 'k = f"{prefix}/{robot}/wheel/{n}/setpoint"',
                'label = "cmd/polar"', 'k = f"{root}/clock/sync/{name}"', 'k = f"{root}/odom"',
                'base = "sim/wheel"', 'p = "wheel/*/alive"', 'r = r"^wheel/\\d+/state$"', 'k = "omni/seed/status"', 'k = f"{prefix}/{robot}/status"', 't = "drive/active"'):
        assert caught(src), src
    for src in ('"""Subscribes to wheel/<n>/state."""', 'x = "status"', 'p = "docs/overview.md"',
                'c = "clock"', 'u = "tcp/127.0.0.1:7447"', 'p = f"/proc/{pid}/status"', 'f = "deploy/robots/seed-sim.toml"'):
        assert not caught(src), src


def test_roleKeys_areKeysOfTheSchema() -> None:
    bad = [f"{role}.{verb}: {t}" for role, rows in ROLE_KEYS.items() for verb, ts in rows.items() for t in ts
           if template_of(t) is None]
    assert not bad, bad


# --------------------------------------------------------------------------------- layers

# master_py's modules, lowest first: a module may import from its own layer or below, never above.
LAYERS: list[set[str]] = [
    {"messages", "keys", "hints", "_tomledit", "_signals", "py.typed"},
    {"robot", "config", "kinematics", "odometry", "fusion", "control", "trajectory", "keystore", "sysid"},
    {"security", "zconf", "timesource", "boards", "_args", "_edits", "_tuneplot"},
    {"door", "router", "supervisor", "ros2", "qemu_link"},
    {"master", "drive", "teleop", "wheel_test", "calibrate", "characterize", "monitor", "bus", "qemu_bridge", "demo",
     "deploy", "ros2_node"},
    {"cli", "__init__"},
]


def _layer_of(module: str) -> int:
    top = module.split(".")[0]
    for i, layer in enumerate(LAYERS):
        if top in layer:
            return i
    raise AssertionError(f"omnirt.{module} is in no layer of tests/test_layers.py: place it")


def _module_name(path: Path) -> str:
    rel = path.relative_to(PKG).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__" and len(parts) > 1:
        parts.pop()
    return ".".join(parts)


def _imports(path: Path, module: str) -> set[str]:
    """omnirt modules that ``module`` imports (relative or absolute), as dotted names in the package."""
    is_pkg = path.name == "__init__.py"
    here = module.split(".") if is_pkg else module.split(".")[:-1]
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = here[: len(here) - (node.level - 1)] if node.level > 1 else here
                target = [*base, *(node.module.split(".") if node.module else [])]
            elif node.module and node.module.split(".")[0] == "omnirt":
                target = node.module.split(".")[1:]
            else:
                continue
            if not node.module:  # from . import x
                out.update(".".join([*target, a.name]) for a in node.names)
            elif target:
                out.add(".".join(target))
        elif isinstance(node, ast.Import):
            out.update(".".join(a.name.split(".")[1:]) for a in node.names if a.name.split(".")[0] == "omnirt")
    return {m for m in out if m}


def _graph() -> dict[str, set[str]]:
    files = {_module_name(p): p for p in PKG.rglob("*.py")}
    graph = {}
    for mod, path in files.items():
        deps = set()
        for dep in _imports(path, mod):
            while dep and dep not in files:  # omnirt.messages.Twist -> omnirt.messages
                dep = dep.rpartition(".")[0]
            if dep and dep != mod:
                deps.add(dep)
        graph[mod] = deps
    return graph


def test_masterPy_importsOnlyItsOwnLayerOrBelow() -> None:
    upward = []
    for mod, deps in sorted(_graph().items()):
        for dep in sorted(deps):
            if mod.split(".")[0] == dep.split(".")[0]:
                continue  # inside one package (deploy, monitor, kinematics): its own order, checked as cycles
            if _layer_of(dep) > _layer_of(mod):
                upward.append(f"omnirt.{mod} (layer {_layer_of(mod)}) imports omnirt.{dep} (layer {_layer_of(dep)})")
    assert not upward, "\n".join(upward)


def _cycles(graph: dict[str, set[str]]) -> list[str]:
    state: dict[str, int] = {}
    cycles: list[str] = []

    def visit(m: str, stack: list[str]) -> None:
        state[m] = 1
        for d in sorted(graph.get(m, ())):
            if state.get(d) == 1:
                cycles.append(" -> ".join([*stack[stack.index(d):], d]))
            elif d not in state:
                visit(d, [*stack, d])
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])
    return cycles


def test_masterPy_hasNoImportCycle() -> None:
    cycles = _cycles(_graph())
    assert not cycles, "\n".join(cycles)


def test_theLayerChecks_seeAnUpwardImportAndACycle(tmp_path: Path) -> None:
    """The checks above must fail on what they are there to stop."""
    fake = tmp_path / "x.py"
    fake.write_text("from .master import Master\nfrom . import timesource\nimport omnirt.deploy._plan\n")
    assert _imports(fake, "config") == {"master", "timesource", "deploy._plan"}
    assert _layer_of("master") > _layer_of("config")  # config importing master is upward
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == ["a -> b -> c -> a"]
    assert _cycles({"a": {"b"}, "b": set()}) == []


MAX_LINES = 700  # a hand-written source file longer than this has more than one job: split it
SOURCE = {".py", ".c", ".h", ".rs", ".sh", ".cmake"}


def _hand_written_sources() -> list[Path]:
    out = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard"], cwd=ROOT,
                         capture_output=True, text=True, check=True).stdout.split()
    files = []
    for rel in out:
        p = ROOT / rel
        parts = Path(rel).parts
        if "tests" in parts or not p.is_file():
            continue  # tests aside (the rule)
        script = p.suffix == "" and parts[0] in ("bench", "deploy") and os.access(p, os.X_OK)
        if p.suffix not in SOURCE and not script:
            continue
        head = p.read_text(encoding="utf-8", errors="replace")[:400]
        if "Generated by" in head or "Do not edit" in head:
            continue
        files.append(p)
    return files


def test_noHandWrittenSourceFile_over700Lines() -> None:
    files = _hand_written_sources()
    assert any(p.name == "master.py" for p in files) and any(p.suffix == ".c" for p in files)  # it sees them
    long = {str(p.relative_to(ROOT)): n for p in files
            if (n := len(p.read_text(encoding="utf-8", errors="replace").splitlines())) > MAX_LINES}
    assert not long, f"over {MAX_LINES} lines (split along a seam): {long}"


def test_readme_isTheFiveMinuteRead() -> None:
    n = len((ROOT / "README.md").read_text(encoding="utf-8").splitlines())
    assert n <= 170, f"README.md is {n} lines: move the depth to docs/ and link it"
