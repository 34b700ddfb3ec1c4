"""The house's layers hold (docs/architecture.md): every module of warpose imports, at module top,
only modules of its own layer or of the layers below it, and the import graph has no cycle.

Read from the source (the AST of every file), so a lazy import cannot hide an edge:

* warpose's own modules are imported at module top, never inside a function (the one exception:
  the package's lazy face, ``warpose.__getattr__``); inside a function only the heavy optional
  packages are imported (and Warp's private modules, behind a version guard);
* each module belongs to one layer (:data:`LAYERS`) and imports only the layers :data:`MAY_IMPORT`
  allows it: kernels -> search -> api -> jobs -> distributed -> cli, with the inputs and models
  below them and the outputs (usd, plot, view) beside them;
* the graph of warpose's own imports is acyclic, and every module imports;
* the modules below Warp (skeletons, geometry, files, results, metrics, pictures, USD) run where
  Warp is not even imported;
* ``warpose.kernels`` is an ordinary package of the source tree: the top-level ``kernels/``
  folder, through the ``warpose/kernels`` link, with no ``__path__`` trick; every kernel module
  declares ``__all__``.
"""

from __future__ import annotations

import ast
import importlib
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "warpose"

#: Layer of each module, by the longest matching name prefix.
LAYERS = {
    "warpose": "face",  # the package's __init__: __version__, the errors, a lazy face
    "warpose.__main__": "cli",
    "warpose.kernels": "kernels",
    "warpose.errors": "core", "warpose.extras": "core", "warpose.quat": "core", "warpose.camera": "core",
    "warpose.geometry64": "core", "warpose.skel": "core", "warpose.skeleton": "core", "warpose.models": "core",
    "warpose.io": "core", "warpose.clean": "core", "warpose.record": "core", "warpose.result": "core",
    "warpose.dataset": "core", "warpose.sequence": "core", "warpose.strict_json": "core",
    "warpose.device": "runtime", "warpose.state": "runtime", "warpose.render": "runtime",
    "warpose.models.render": "runtime",
    "warpose.search": "search", "warpose.memory": "search", "warpose.kernel_cache": "search",
    "warpose.api": "api",
    "warpose.usd": "outputs", "warpose.plot": "outputs", "warpose.view": "outputs", "warpose.blender_addon": "outputs",
    "warpose.video": "outputs",
    "warpose.jobs": "jobs", "warpose.track": "jobs",
    "warpose.distributed": "distributed",
    "warpose.synth": "evaluation", "warpose.metrics": "evaluation", "warpose.paper": "evaluation",
    "warpose.bench": "evaluation", "warpose.synth_sequence": "evaluation",
    "warpose.cli": "cli",
}
_BELOW_WARP = {"face", "core"}
MAY_IMPORT = {
    "face": {"face", "core"},
    "kernels": {"kernels"},  # device code only: nothing of the host side
    "core": _BELOW_WARP,  # NumPy host code: never Warp, the kernels or the search
    "runtime": _BELOW_WARP | {"kernels", "runtime"},
    "search": _BELOW_WARP | {"kernels", "runtime", "search"},
    "api": _BELOW_WARP | {"kernels", "runtime", "search", "api"},
    "outputs": _BELOW_WARP | {"outputs"},  # beside the search: pictures and files of results
    "jobs": _BELOW_WARP | {"runtime", "search", "api", "outputs", "jobs"},
    "distributed": _BELOW_WARP | {"runtime", "search", "api", "outputs", "jobs", "distributed"},  # jobs over Ray
    "evaluation": _BELOW_WARP | {"kernels", "runtime", "search", "api", "outputs", "jobs", "evaluation"},
    "cli": _BELOW_WARP | {"kernels", "runtime", "search", "api", "outputs", "jobs", "distributed", "evaluation", "cli"},
}
#: What a function may import (the heavy optional packages, at the top of the function that needs them).
LAZY_OK = {"open3d", "pxr", "matplotlib", "mpl_toolkits", "ray", "trimesh", "mujoco", "viser", "PIL", "torch", "scipy",
           "bpy", "pybullet", "dm_control", "tomli", "av", "fsspec", "s3fs"}
#: Warp's private modules, read behind a guard against other Warp versions (warpose.device, .kernel_cache).
LAZY_OK_PREFIXES = ("warp._src",)
#: Modules that must run without Warp.
WARP_FREE = ("warpose.skeleton", "warpose.geometry64", "warpose.io", "warpose.clean", "warpose.result",
             "warpose.dataset", "warpose.metrics", "warpose.plot", "warpose.usd", "warpose.view", "warpose.models",
             "warpose.camera")


def _modules() -> dict[str, Path]:
    """Module name -> file, for every module of the package (the kernels through their link)."""
    out = {}
    for dirpath, _, files in os.walk(PKG, followlinks=True):
        for f in files:
            if f.endswith(".py"):
                p = Path(dirpath) / f
                parts = p.relative_to(ROOT).with_suffix("").parts
                name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
                out[name] = p
    return out


MODULES = _modules()


def _layer(name: str) -> str:
    best = max((k for k in LAYERS if name == k or name.startswith(k + ".")), key=len)
    return LAYERS[best]


def _resolve(module: str, node: ast.ImportFrom | ast.Import) -> list[str]:
    """The warpose modules an import statement of ``module`` names."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names if a.name.split(".")[0] == "warpose"]
    if node.level == 0:
        base = node.module or ""
        if base.split(".")[0] != "warpose":
            return []
    else:
        pkg = module if MODULES[module].name == "__init__.py" else module.rsplit(".", 1)[0]
        parts = pkg.split(".")
        parts = parts[: len(parts) - (node.level - 1)]
        base = ".".join(parts + ([node.module] if node.module else []))
    out = []
    for a in node.names:  # ``from . import step`` names a module
        sub = f"{base}.{a.name}"
        out.append(sub if sub in MODULES else base)
    return out


def _imports(module: str):
    """(module-level warpose imports, function-level imports as (function, statement, names))."""
    tree = ast.parse(MODULES[module].read_text())
    top, inner = set(), []
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            for sub in ast.walk(node):
                if isinstance(sub, (ast.Import, ast.ImportFrom)):
                    inner.append((node.name, sub))
    inner_ids = {id(s) for _, s in inner}
    for node in ast.walk(tree):
        if isinstance(node, (ast.Import, ast.ImportFrom)) and id(node) not in inner_ids:
            top.update(m for m in _resolve(module, node) if m != module)
    return top, inner


GRAPH = {m: _imports(m)[0] for m in MODULES}


def test_every_module_is_known_to_a_layer():
    assert "warpose.jobs" in MODULES and "warpose.kernels.fitness" in MODULES and "warpose.cli" in MODULES
    for m in MODULES:
        assert _layer(m) in MAY_IMPORT, m


def test_warposes_own_modules_are_imported_at_module_top():
    """Inside a function only heavy optional packages are imported, never a module of warpose."""
    bad = []
    for m in MODULES:
        for fn, node in _imports(m)[1]:
            if m == "warpose" and fn == "__getattr__":
                continue  # the package's lazy face (PEP 562)
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module or ""]
            own = node.level > 0 if isinstance(node, ast.ImportFrom) else False
            for n in names:
                if own or n.split(".")[0] == "warpose" or not (n.split(".")[0] in LAZY_OK or n.startswith(LAZY_OK_PREFIXES)):
                    bad.append(f"{m}: {fn}() imports {'.' * getattr(node, 'level', 0)}{n}")
    assert not bad, "imports inside functions:\n" + "\n".join(bad)


def test_imports_point_down_the_layers():
    bad = [f"{m} ({_layer(m)}) imports {d} ({_layer(d)})" for m, deps in GRAPH.items() for d in sorted(deps)
           if _layer(d) not in MAY_IMPORT[_layer(m)]]
    assert not bad, "imports against the layers:\n" + "\n".join(bad)


def test_the_import_graph_has_no_cycle():
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for d in sorted(GRAPH.get(m, ())):
            if state.get(d) == 1:
                raise AssertionError("import cycle: " + " -> ".join(stack[stack.index(d):] + [d]))
            if d not in state:
                visit(d)
        stack.pop()
        state[m] = 2

    for m in sorted(GRAPH):
        if m not in state:
            visit(m)


@pytest.mark.parametrize("module", sorted(m for m in MODULES if m not in ("warpose.blender_addon", "warpose.__main__")))
def test_every_module_imports(module):
    importlib.import_module(module)


def test_the_modules_below_warp_run_without_it():
    code = ("import sys; import " + ", ".join(WARP_FREE) + "\n"
            "print(sorted(m for m in sys.modules if m == 'warp' or m.startswith('warp.')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                         env={**os.environ, "PYTHONPATH": str(ROOT)}, cwd=ROOT)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.strip() == "[]", out.stdout


def test_the_kernels_are_an_ordinary_package_of_the_source_tree():
    code = ("import warpose, warpose.kernels, warpose.kernels.fitness as f\n"
            "print(len(warpose.__path__), warpose.kernels.__name__, f.__name__, warpose.kernels.__file__)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                         env={**os.environ, "PYTHONPATH": str(ROOT)}, cwd=ROOT / "tests")
    assert out.returncode == 0, out.stderr[-3000:]
    n, name, fname, path = out.stdout.split()
    assert (n, name, fname) == ("1", "warpose.kernels", "warpose.kernels.fitness")
    assert Path(path).resolve() == (ROOT / "kernels" / "__init__.py").resolve()  # the top-level folder's files
    assert (PKG / "kernels").is_symlink() and (PKG / "kernels").resolve() == (ROOT / "kernels").resolve()


def test_every_kernel_module_declares_all():
    for m, p in MODULES.items():
        if not m.startswith("warpose.kernels.") or p.name == "__init__.py":
            continue
        mod = importlib.import_module(m)
        assert isinstance(getattr(mod, "__all__", None), (list, tuple)) and mod.__all__, f"{m} has no __all__"
        missing = [n for n in mod.__all__ if not hasattr(mod, n)]
        assert not missing, f"{m}.__all__ names what it lacks: {missing}"
