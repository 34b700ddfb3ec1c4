"""Every kernel's arguments say their role (issue 25): grouped under "# Model:", "# Data in:",
"# Data out:" and "# Data in/out:" comments, and every state argument (an array or a struct)
of a Data group suffixed by its role, as newton's kernels are:

* ``_in``: only read; ``_out``: written, its earlier contents never read (reading back what
  the same thread wrote earlier in the launch does not make it an input); ``_inout``: its
  earlier contents read and it is written (a sum into it, an atomic, a conditional update of
  a value read first);
* the model's tables (the structs ``SkeletonModel``, ``Images``, ``Clock``, and arrays such
  as ``swap_maps``) sit in the "# Model:" group, before the Data groups, and keep their names;
* a suffix agrees with its group (``_in`` under "Data in", ...), scalars sit in "Model" or
  "Data in" and have no suffix.

What is checked from the source (the AST, no Warp): the groups and suffixes above; that an
``_in`` argument or a model array is never written in the kernel's body (a subscript
assignment or augmented assignment to it or to a field of it, through a plain alias
``s = x`` too; a ``wp.atomic_*`` call with it first; or passing it where a ``@wp.func`` writes
its parameter, found through the functions of ``kernels/`` to a fixed point); and that every
``_out`` and ``_inout`` argument is written somewhere. Whether an ``_out``'s earlier contents
are read is a matter of order within the thread, which this test does not follow: that part
is the reviewer's. The checker runs on made-up kernels too, to show it refuses what it must.
"""

from __future__ import annotations

import ast
import io
import pathlib
import tokenize

ROOT = pathlib.Path(__file__).resolve().parents[1]
SOURCES = sorted((ROOT / "kernels").glob("*.py")) + [ROOT / "warpose" / "search" / "step.py"]
SUFFIX = {"in": "_in", "out": "_out", "inout": "_inout"}


def _decorator(fn: ast.FunctionDef) -> str | None:
    for d in fn.decorator_list:
        t = d.func if isinstance(d, ast.Call) else d
        if isinstance(t, ast.Attribute) and isinstance(t.value, ast.Name) and t.value.id == "wp" \
                and t.attr in ("kernel", "func"):
            return t.attr
    return None


def _is_state(ann: ast.expr | None) -> bool:
    """An array (``wp.array*[...]``) or a struct (a capitalised type name) rather than a scalar,
    vector or matrix."""
    if isinstance(ann, ast.Subscript):
        v = ann.value
        return isinstance(v, ast.Attribute) and v.attr.startswith("array")
    if isinstance(ann, ast.Attribute):
        return ann.attr[:1].isupper()
    if isinstance(ann, ast.Name):
        return ann.id[:1].isupper()
    return False


def _is_array(ann: ast.expr | None) -> bool:
    return isinstance(ann, ast.Subscript) and _is_state(ann)


def _root(expr: ast.expr, alias: dict) -> str | None:
    """The name an expression is a part of: ``x``, ``x.field``, through ``s = x`` aliases."""
    while isinstance(expr, ast.Attribute):
        expr = expr.value
    if isinstance(expr, ast.Name):
        return alias.get(expr.id, expr.id)
    return None


def _callee(call: ast.Call) -> str | None:
    f = call.func
    return f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else None


def _written(fn: ast.FunctionDef, writes: dict[str, set[int]]) -> set[str]:
    """The parameters of ``fn`` its body writes (``writes``: which positional parameters each
    ``@wp.func`` writes)."""
    params = {a.arg for a in fn.args.args}
    alias = {}
    for node in ast.walk(fn):
        if isinstance(node, ast.Assign) and len(node.targets) == 1 and isinstance(node.targets[0], ast.Name) \
                and isinstance(node.value, ast.Name) and node.value.id in params:
            alias[node.targets[0].id] = node.value.id
    out = set()
    for node in ast.walk(fn):
        targets = node.targets if isinstance(node, ast.Assign) else [node.target] if isinstance(node, ast.AugAssign) \
            else []
        for t in targets:
            if isinstance(t, ast.Subscript):
                out.add(_root(t.value, alias))
        if isinstance(node, ast.Call):
            name = _callee(node)
            if name and name.startswith("atomic_") and node.args:
                out.add(_root(node.args[0], alias))
            for i, a in enumerate(node.args):
                if i in writes.get(name, ()):
                    out.add(_root(a, alias))
    return out & params


def _func_writes(trees: list[ast.Module]) -> dict[str, set[int]]:
    """Which positional parameters each ``@wp.func`` writes, to a fixed point (a function that
    passes a parameter on to one that writes it writes it; same-named functions are merged)."""
    funcs = [n for t in trees for n in ast.walk(t) if isinstance(n, ast.FunctionDef) and _decorator(n) == "func"]
    writes: dict[str, set[int]] = {}
    changed = True
    while changed:
        changed = False
        for fn in funcs:
            names = [a.arg for a in fn.args.args]
            idx = {names.index(p) for p in _written(fn, writes)} | writes.get(fn.name, set())
            if idx != writes.get(fn.name, set()):
                writes[fn.name] = idx
                changed = True
    return writes


def _group(comment: str) -> str | None:
    c = comment.lstrip("#").strip().lower()
    if c.startswith("model"):
        return "model"
    if c.startswith("data in/out"):
        return "inout"
    if c.startswith("data in"):
        return "in"
    if c.startswith("data out"):
        return "out"
    return None


def kernel_roles(sources: dict[str, str]) -> list[str]:
    """The role problems of every ``@wp.kernel`` in ``sources`` (name -> Python text), one line each."""
    trees = {name: ast.parse(text) for name, text in sources.items()}
    writes = _func_writes(list(trees.values()))
    problems = []
    for name, tree in trees.items():
        groups = []  # (line, group) of every group comment of the file
        for tok in tokenize.generate_tokens(io.StringIO(sources[name]).readline):
            if tok.type == tokenize.COMMENT and tok.line.strip().startswith("#") and _group(tok.string):
                groups.append((tok.start[0], _group(tok.string)))
        for k in (n for n in ast.walk(tree) if isinstance(n, ast.FunctionDef) and _decorator(n) == "kernel"):
            where = f"{name}:{k.lineno} {k.name}"
            written = _written(k, writes)
            seen = []
            for a in k.args.args:
                g = [grp for line, grp in groups if k.lineno <= line < a.lineno]
                group = g[-1] if g else None
                seen.append(group)
                role = next((r for r, s in SUFFIX.items() if a.arg.endswith(s)), None)
                if group is None:
                    problems.append(f"{where}: {a.arg} is in no group (# Model: / # Data in: / ...)")
                    continue
                if group == "model":
                    if role:
                        problems.append(f"{where}: {a.arg} is a model argument with a role suffix")
                    if _is_array(a.annotation) and a.arg in written:
                        problems.append(f"{where}: model array {a.arg} is written")
                    if any(s != "model" for s in seen[:-1]):
                        problems.append(f"{where}: model argument {a.arg} comes after a Data group")
                    continue
                if not _is_state(a.annotation):
                    if role or group != "in":
                        problems.append(f"{where}: scalar {a.arg} belongs in the Model or Data in group, unsuffixed")
                    continue
                if role is None:
                    problems.append(f"{where}: {a.arg} has no role suffix (_in, _out, _inout)")
                    continue
                if role != group:
                    problems.append(f"{where}: {a.arg} sits in the Data {group} group")
                if role == "in" and a.arg in written:
                    problems.append(f"{where}: {a.arg} is written")
                if role in ("out", "inout") and a.arg not in written:
                    problems.append(f"{where}: {a.arg} is never written (an input?)")
    return problems


def _sources() -> dict[str, str]:
    return {str(p.relative_to(ROOT)): p.read_text() for p in SOURCES}


def test_every_kernel_argument_says_its_role():
    """The kernels of ``kernels/`` and the search's own two in ``search/step.py`` pass."""
    srcs = _sources()
    n = sum(1 for t in srcs.values() for node in ast.walk(ast.parse(t))
            if isinstance(node, ast.FunctionDef) and _decorator(node) == "kernel")
    assert n >= 30, f"only {n} kernels found"
    assert kernel_roles(srcs) == []


_MADE_UP = '''
import warp as wp

@wp.func
def put(a: wp.array[float], i: int):
    a[i] = 1.0

@wp.func
def put_on(x: wp.array[float], i: int):
    put(x, i)

@wp.kernel
def k(
    # Model:
    table: wp.array[float],
    # Data in:
    x_in: wp.array[float],
    y_in: wp.array[float],
    z_in: wp.array[float],
    w: wp.array[float],
    # Data out:
    out_out: wp.array[float],
    never_out: wp.array[float],
    sum_in: wp.array[float],
    # Data in/out:
    n_inout: wp.array[int],
):
    i = wp.tid()
    s = y_in
    s[i] = x_in[i]
    put_on(z_in, i)
    x_in[i] += 1.0
    table[i] = 0.0
    wp.atomic_add(n_inout, 0, 1)
    out_out[i] = w[i] + sum_in[i]
'''


def test_the_checker_refuses_what_it_must():
    """A made-up kernel breaking each rule gets one line per break; a written ``_in`` is found
    directly, through an alias and through two ``@wp.func`` calls."""
    got = kernel_roles({"made_up.py": _MADE_UP})
    expect = ["x_in is written", "y_in is written", "z_in is written", "model array table is written",
              "w has no role suffix", "never_out is never written", "sum_in sits in the Data out group"]
    for e in expect:
        assert any(e in g for g in got), (e, got)
    assert len(got) == len(expect), got
    assert not any("n_inout" in g or "out_out" in g for g in got)


def test_an_ungrouped_or_misplaced_argument_is_refused():
    """No group comment, a model argument after the Data groups, a suffixed model argument and
    a scalar in a Data out group are each refused."""
    src = '''
import warp as wp

@wp.kernel
def k(a: wp.array[float], b_out: wp.array[float]):
    b_out[0] = a[0]

@wp.kernel
def j(
    # Data in:
    a_in: wp.array[float],
    # Model:
    clock: Clock,
    t_in: Images,
    # Data out:
    n: int,
    b_out: wp.array[float],
):
    b_out[0] = a_in[0]
'''
    got = kernel_roles({"made_up.py": src})
    for e in ["a is in no group", "b_out is in no group", "model argument clock comes after a Data group",
              "t_in is a model argument with a role suffix", "scalar n belongs in the Model or Data in group"]:
        assert any(e in g for g in got), (e, got)
