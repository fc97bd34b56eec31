"""Architecture rules, checked statically with `ast` (no JAX compile; only the result-status test
imports skillgeo, lazily).  The rules (issue 17):

(a) no module imports a `_private` name of another skillgeo/benchmarks module (`from m import _x`,
    `mod._x` on a module object, `getattr(mod, "_x")` / monkeypatching by name); a private module
    (`skillgeo.sim._x`) is private to its package.  Third-party private API is listed apart;
(b) no file in skillgeo/ over 500 lines;
(c) no import cycles among skillgeo and benchmarks modules (function-local imports included);
(d) no upward imports by layer (`FLOORS`);
(e) one status vocabulary: every result pytree has a `status` field (codes of `skillgeo.status`),
    and no module but skillgeo/status.py defines its own table of status names.

Limits: only names bound by `import` statements (and `importlib.import_module("<constant>")`) are
known to be modules; a module object reached through a variable, a computed string or an f-string is
not followed.
"""

from __future__ import annotations

import ast
import dataclasses
import functools
import importlib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PROJECT = ("skillgeo", "benchmarks")  # our packages: their private names are ours to police
SCANNED = ("skillgeo", "benchmarks", "tests")
MAX_LINES = 500

# layer floors: a module may import its own floor or lower (longest prefix wins).  `skillgeo`
# itself (skillgeo/__init__.py, the package face) sits at the highest floor it imports.
FLOORS = {
    "skillgeo._jit": 0,
    "skillgeo._checks": 0,
    "skillgeo.status": 0,
    "skillgeo.errors": 0,
    "skillgeo.compile_cache": 0,
    "skillgeo.manifold": 1,
    "skillgeo.geodesics": 2,
    "skillgeo.parallel": 2,
    "skillgeo.sim": 2,  # generic simulation: must not import robots or experiments
    "skillgeo.robots": 3,
    "skillgeo.skill": 4,  # your own robot: learn / plan / check (uses robots.generic)
    "skillgeo.experiments": 4,
    "skillgeo.cli": 5,
    "benchmarks": 6,  # nothing in skillgeo imports the benchmarks
}
FACE = "skillgeo"

# Third-party private API, excluded from rule (a) but listed here so that a new use is a decision:
# {file: private modules / attributes used}.  Known and not policed by (a) because the object's type
# is not known statically: `jitted._cache_size()` (jax's private cache counter on jitted functions).
THIRD_PARTY_PRIVATE = {
    # the CPU Cholesky lowering workaround (pinned jax version, checked on import) and its undo
    "skillgeo/sim/jax_compat.py": {"jax._src.lax", "jax._src.lax.linalg._cholesky_lowering",
                                   "jax._src.lax.linalg._cholesky_cpu_lowering"},
    # jax._src.monitoring's unregister_* (the public jax.monitoring lacks them in some versions)
    "benchmarks/bench_core.py": {"jax._src"},
}

# result pytrees that must carry a `status` (skillgeo.status codes): (name, where to find it).
# "skillgeo" means the package face; otherwise the class is looked up by name in skillgeo/ (so a
# move does not break the test) and is xfail "pending" while no module defines it.
RESULT_CLASSES = [
    ("GeodesicResult", "skillgeo"),
    ("ConstrainedResult", "skillgeo"),
    ("ReachResult", "skillgeo"),
    ("ProjectResult", "skillgeo"),
    ("StepBatch", "skillgeo.robots.nao"),  # the Nao step planner's batch of steps
    ("StepSolution", "skillgeo.robots.nao"),  # the Nao training-data IK solutions
    ("RolloutOutcome", "skillgeo.robots.nao"),  # the MJX rollout outcome
]
STATUS_MODULE = "skillgeo/status.py"


# ---------------------------------------------------------------------------------------------
# the module table and an import scanner


@dataclasses.dataclass(frozen=True)
class Module:
    name: str  # dotted ("tests.test_fit" for tests, which are not a package)
    path: Path
    is_pkg: bool

    @property
    def rel(self) -> str:
        return self.path.relative_to(ROOT).as_posix()


@functools.lru_cache(maxsize=None)
def modules() -> dict[str, Module]:
    out = {}
    for top in SCANNED:
        for p in sorted((ROOT / top).rglob("*.py")):
            parts = list(p.relative_to(ROOT).with_suffix("").parts)
            is_pkg = parts[-1] == "__init__"
            if is_pkg:
                parts = parts[:-1]
            name = ".".join(parts)
            out[name] = Module(name, p, is_pkg)
    return out


@functools.lru_cache(maxsize=None)
def tree(name: str) -> ast.Module:
    m = modules()[name]
    return ast.parse(m.path.read_text(), filename=str(m.path))


def is_project(mod: str) -> bool:
    return any(mod == t or mod.startswith(t + ".") for t in PROJECT)


def is_private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def private_component(mod: str) -> int | None:
    """Index of the first private component of a dotted module name, or None."""
    for i, part in enumerate(mod.split(".")):
        if is_private(part):
            return i
    return None


@dataclasses.dataclass(frozen=True)
class Import:
    importer: str
    line: int
    target: str  # the module whose code the import runs (a submodule, or the module a name is taken from)
    name: str | None  # the name taken from `target` (None: the module itself is bound)
    bound: str | None  # local name bound to a module object (None: not a module)
    type_only: bool  # under `if TYPE_CHECKING:`


def _base(m: Module, node: ast.ImportFrom) -> str:
    if not node.level:
        return node.module or ""
    pkg = m.name.split(".") if m.is_pkg else m.name.split(".")[:-1]
    pkg = pkg[: len(pkg) - (node.level - 1)]
    return ".".join(pkg + ([node.module] if node.module else []))


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


@functools.lru_cache(maxsize=None)
def imports(name: str) -> tuple[Import, ...]:
    """Every import statement of a module, module level and function-local alike."""
    return scan_imports(modules()[name], tree(name))


def scan_imports(m: Module, root: ast.Module) -> tuple[Import, ...]:
    name, mods, out = m.name, modules(), []

    def visit(node, type_only):
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            for child in node.body:
                visit(child, True)
            for child in node.orelse:
                visit(child, type_only)
            return
        if isinstance(node, ast.Import):
            for a in node.names:
                # `import a.b.c` runs a.b.c and binds `a`; `import a.b.c as z` binds z = a.b.c
                bound = a.asname or a.name.split(".")[0]
                out.append(Import(name, node.lineno, a.name, None, bound, type_only))
        elif isinstance(node, ast.ImportFrom):
            base = _base(m, node)
            for a in node.names:
                full = f"{base}.{a.name}"
                if a.name == "*":
                    out.append(Import(name, node.lineno, base, "*", None, type_only))
                elif full in mods:
                    out.append(Import(name, node.lineno, full, None, a.asname or a.name, type_only))
                else:
                    out.append(Import(name, node.lineno, base, a.name, None, type_only))
        for child in ast.iter_child_nodes(node):
            visit(child, type_only)

    visit(root, False)
    return tuple(out)


def project_edges(name: str, include_type_only: bool = True) -> set[str]:
    """Project modules that `name` imports (resolved to files)."""
    mods = modules()
    return {
        i.target
        for i in imports(name)
        if i.target in mods and is_project(i.target) and i.target != name and (include_type_only or not i.type_only)
    }


def library_modules() -> list[str]:
    return [n for n in modules() if is_project(n)]


# ---------------------------------------------------------------------------------------------
# (a) private names


class _PrivateUse(ast.NodeVisitor):
    """Finds private attributes of module objects: `mod._x`, `getattr(mod, "_x")`,
    `monkeypatch.setattr(mod, "_x", ...)` or any call passing a module and a "_x" string,
    `monkeypatch.setattr("skillgeo.m._x", ...)`.  Scopes: module, class, function, lambda."""

    def __init__(self, m: Module, root: ast.Module):
        self.module, self.name = m, m.name
        self.scopes: list[dict[str, str | None]] = []
        self.found: list[tuple[int, str]] = []
        self.attrs: list[tuple[int, str, str]] = []  # (line, project module, attribute read)
        self._pre = {}  # scope node -> {local name: module path or None}
        self._collect(root)
        self.visit(root)

    # names bound in each scope: by imports (to modules) or otherwise (to None)
    def _collect(self, root):
        def bindings(scope_node):
            b: dict[str, str | None] = {}
            if isinstance(scope_node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
                a = scope_node.args
                for arg in [*a.posonlyargs, *a.args, *a.kwonlyargs, a.vararg, a.kwarg]:
                    if arg is not None:
                        b[arg.arg] = None
            todo = list(ast.iter_child_nodes(scope_node))
            while todo:
                n = todo.pop()
                if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                    b.setdefault(n.name, None)
                    continue  # a new scope
                if isinstance(n, ast.Lambda):
                    continue
                if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Store):
                    b.setdefault(n.id, None)
                if isinstance(n, ast.Assign) and len(n.targets) == 1 and isinstance(n.targets[0], ast.Name):
                    mod = _import_module_call(n.value)
                    if mod:
                        b[n.targets[0].id] = mod
                todo.extend(ast.iter_child_nodes(n))
            return b

        scope_imports: dict[ast.AST, dict[str, str]] = {}

        def walk(node, scope):
            for child in ast.iter_child_nodes(node):
                if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef, ast.Lambda)):
                    walk(child, child)
                    continue
                if isinstance(child, (ast.Import, ast.ImportFrom)):
                    sub = _imports_of(self.module, child)
                    scope_imports.setdefault(scope, {}).update(sub)
                walk(child, scope)

        walk(root, root)
        nodes = [root, *(n for n in ast.walk(root) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef,
                                                                       ast.ClassDef, ast.Lambda)))]
        for n in nodes:
            b = bindings(n)
            b.update(scope_imports.get(n, {}))  # an import binding wins over a plain assignment
            self._pre[n] = b

    def lookup(self, ident: str) -> str | None:
        for s in reversed(self.scopes):
            if ident in s:
                return s[ident]
        return None

    def module_of(self, node) -> str | None:
        """Dotted module path an expression evaluates to, when it is a known module object."""
        if isinstance(node, ast.Name):
            return self.lookup(node.id)
        if isinstance(node, ast.Attribute):
            base = self.module_of(node.value)
            if base is None:
                return None
            full = f"{base}.{node.attr}"
            if is_project(base):
                return full if full in modules() else None
            return full  # third party: any attribute chain (only its private parts matter)
        return None

    def _scoped(self, node):
        self.scopes.append(self._pre.get(node, {}))
        self.generic_visit(node)
        self.scopes.pop()

    visit_Module = visit_FunctionDef = visit_AsyncFunctionDef = visit_ClassDef = visit_Lambda = _scoped

    def visit_Attribute(self, node):
        base = self.module_of(node.value)
        if base is not None and is_private(node.attr) and base != self.name:
            self.found.append((node.lineno, f"{base}.{node.attr}"))
        if base is not None and is_project(base) and isinstance(node.ctx, ast.Load):
            self.attrs.append((node.lineno, base, node.attr))
        self.generic_visit(node)

    def visit_Call(self, node):
        strs = [a.value for a in node.args if isinstance(a, ast.Constant) and isinstance(a.value, str)]
        mods = [m for m in (self.module_of(a) for a in node.args) if m is not None]
        for s in strs:
            # getattr(mod, "_x"), setattr / monkeypatch.setattr(mod, "_x", v), spy(monkeypatch, mod, "_x")
            if mods and is_private(s):
                self.found.extend((node.lineno, f"{m}.{s} (by name)") for m in mods)
            elif "." in s and is_project(s.split(".")[0]) and private_component(s) is not None:
                self.found.append((node.lineno, f"{s} (by dotted name)"))  # monkeypatch.setattr("skillgeo.m._x", v)
        self.generic_visit(node)


def _import_module_call(value) -> str | None:
    """`importlib.import_module("<constant>")` -> the module name."""
    if (isinstance(value, ast.Call) and isinstance(value.func, ast.Attribute) and value.func.attr == "import_module"
            and value.args and isinstance(value.args[0], ast.Constant) and isinstance(value.args[0].value, str)):
        return value.args[0].value
    return None


def _imports_of(m: Module, node) -> dict[str, str]:
    """{bound local name: module path} of one import statement."""
    mods, out = modules(), {}
    if isinstance(node, ast.Import):
        for a in node.names:
            top = a.name.split(".")[0]
            out[a.asname or top] = a.name if a.asname else top
        return out
    base = _base(m, node)
    for a in node.names:
        full = f"{base}.{a.name}"
        if a.name != "*" and (full in mods or not is_project(base)):  # third party: may be a module
            out[a.asname or a.name] = full
    return out


def _owner_ok(importer: str, target: str) -> bool:
    """A private module a._b.c is usable by modules of its package `a` only."""
    i = private_component(target)
    if i is None:
        return True
    pkg = ".".join(target.split(".")[:i])
    return importer == pkg or importer.startswith(pkg + ".")


def private_uses(m: Module, root: ast.Module) -> tuple[list[str], set[str]]:
    """(project private names used by one module, as 'file:line: what'; third-party private API)."""
    bad, third, name = [], set(), m.name
    for i in scan_imports(m, root):
        if is_project(i.target):
            if i.target == name:
                continue
            if i.name is not None and i.name != "*" and is_private(i.name):
                bad.append(f"{m.rel}:{i.line}: from {i.target} import {i.name}")
            elif not _owner_ok(name, i.target):
                bad.append(f"{m.rel}:{i.line}: private module {i.target} used outside its package")
        else:
            what = i.target if i.name is None else f"{i.target}.{i.name}"
            if private_component(i.target) is not None:
                third.add(i.target)
            elif private_component(what) is not None:
                third.add(what)
    for line, what in _PrivateUse(m, root).found:
        root_name = what.split(" ")[0]
        if not is_project(root_name):
            third.add(root_name)
        elif root_name in modules() and " " not in what and _owner_ok(name, root_name):
            continue  # a private submodule reached as an attribute from inside its package
        else:
            bad.append(f"{m.rel}:{line}: {what}")
    return bad, third


@functools.lru_cache(maxsize=None)
def private_violations() -> tuple[list[str], dict[str, set[str]]]:
    """(project private uses over all scanned files, {file: third-party private uses})."""
    bad, third = [], {}
    for name, m in modules().items():
        b, t = private_uses(m, tree(name))
        bad += b
        if t:
            third[m.rel] = t
    return sorted(set(bad)), third


def test_no_private_names_across_modules():
    bad, _ = private_violations()
    assert not bad, "private names used across modules (give them a public name and a docstring):\n" + "\n".join(bad)


def test_third_party_private_api_is_listed():
    _, third = private_violations()
    unlisted = {f: sorted(w - THIRD_PARTY_PRIVATE.get(f, set())) for f, w in third.items()}
    unlisted = {f: w for f, w in unlisted.items() if w}
    assert not unlisted, f"third-party private API not in THIRD_PARTY_PRIVATE: {unlisted}"


def test_the_private_name_check_can_fail():
    """The scanner itself, on a synthetic test module with every kind of violation (and three
    look-alikes that are fine)."""
    src = (
        "import skillgeo.manifold.lsml as L\n"
        "from skillgeo.manifold.graph import _bottleneck_radius\n"
        "from skillgeo.manifold import graph\n"
        "from skillgeo import _jit\n"
        "import skillgeo\n"
        "from jax._src import core\n"
        "def f(monkeypatch, mod):\n"
        "    L._validate\n"
        "    skillgeo.manifold.graph._temporal_pairs\n"
        "    monkeypatch.setattr(graph, '_temporal_pairs', None)\n"
        "    monkeypatch.setattr('skillgeo.manifold.graph._temporal_pairs', None)\n"
        "    mod._fine_not_a_module\n"
        "    graph.__name__\n"
        "def g(graph):\n"
        "    graph._fine_an_argument_shadows_the_module\n"
    )
    probe = Module("tests.probe", ROOT / "tests" / "probe.py", False)
    bad, third = private_uses(probe, ast.parse(src))
    assert sorted(b.split(": ", 1)[1] for b in bad) == sorted([
        "from skillgeo.manifold.graph import _bottleneck_radius",
        "private module skillgeo._jit used outside its package",
        "skillgeo.manifold.lsml._validate",
        "skillgeo.manifold.graph._temporal_pairs",
        "skillgeo.manifold.graph._temporal_pairs (by name)",
        "skillgeo.manifold.graph._temporal_pairs (by dotted name)",
    ]), bad
    assert third == {"jax._src"}
    inside = Module("skillgeo.manifold.probe", ROOT / "skillgeo" / "manifold" / "probe.py", False)
    assert private_uses(inside, ast.parse("from skillgeo._jit import jit\nfrom skillgeo import _checks\n"))[0] == []


# ---------------------------------------------------------------------------------------------
# full-precision programs: skillgeo's jitted functions are traced by `skillgeo._jit.jit`

# plain jax.jit is allowed only where float32 products at XLA's default precision are intended: MJX
# physics (as MuJoCo's own MJX code runs it) and the Cholesky lowering probe
PLAIN_JIT_ALLOWED = {"skillgeo/_jit.py", "skillgeo/sim/jax_compat.py", "skillgeo/robots/nao/rollout.py", "skillgeo/robots/nao/scene_mjx.py"}


def plain_jit_uses(src: str) -> list[int]:
    """Lines of `jax.jit` used as a decorator, a partial's function or a call."""
    out = []
    for node in ast.walk(ast.parse(src)):
        if isinstance(node, ast.Attribute) and node.attr == "jit" and isinstance(node.value, ast.Name) \
                and node.value.id == "jax":
            out.append(node.lineno)
    return out


def test_programs_are_traced_at_full_precision():
    """On a GPU, jax.jit runs float32 products in TF32: a batch of 64 cup plans on an H100 ended 61
    times at max_iter that way (skill/plan.py used jax.jit), so every skillgeo program is traced by
    `skillgeo._jit.jit` (full precision) unless it is listed in PLAIN_JIT_ALLOWED."""
    bad = {m.rel: plain_jit_uses(m.path.read_text()) for m in modules().values()
           if m.name.startswith("skillgeo") and m.rel not in PLAIN_JIT_ALLOWED}
    bad = {k: v for k, v in bad.items() if v}
    assert not bad, f"use skillgeo._jit.jit instead of jax.jit (TF32 on GPUs): {bad}"


def test_the_plain_jit_check_can_fail():
    assert plain_jit_uses("import jax\n@jax.jit\ndef f(x):\n    return x\n") == [2]
    assert plain_jit_uses("from functools import partial\nimport jax\ng = partial(jax.jit, static_argnames=('n',))\n") == [3]
    assert plain_jit_uses("from skillgeo._jit import jit\n@jit\ndef f(x):\n    return x\n") == []


# ---------------------------------------------------------------------------------------------
# (b) file length


def test_no_file_over_500_lines():
    long = {m.rel: n for m in modules().values() if m.name.startswith("skillgeo")
            for n in [len(m.path.read_text().splitlines())] if n > MAX_LINES}
    assert not long, f"files in skillgeo/ over {MAX_LINES} lines: {long}"


# ---------------------------------------------------------------------------------------------
# (c) import cycles


def strongly_connected(graph: dict[str, set[str]]) -> list[list[str]]:
    """Tarjan's strongly connected components with more than one module."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def connect(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                connect(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            connect(v)
    return out


def _cycle_detail(comp: list[str]) -> str:
    inside = set(comp)
    lines = [f"  {' <-> '.join(comp)}"]
    for a in comp:
        for i in imports(a):
            if i.target in inside and i.target != a and not i.type_only:
                lines.append(f"    {modules()[a].rel}:{i.line} imports {i.target}")
    return "\n".join(dict.fromkeys(lines))


def test_no_import_cycles():
    graph = {n: project_edges(n, include_type_only=False) for n in library_modules()}
    cycles = strongly_connected(graph)
    assert not cycles, "import cycles (function-local imports included):\n" + "\n".join(map(_cycle_detail, cycles))


def test_cycle_finder_can_fail():
    g = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}, "e": {"e"}}
    assert strongly_connected(g) == [["a", "b", "c"]]


# ---------------------------------------------------------------------------------------------
# (d) layers


def floor(name: str, _seen=()) -> int | None:
    if name == FACE:
        if name in _seen:
            return None
        fl = [floor(t, (*_seen, name)) for t in project_edges(FACE)]
        return max([f for f in fl if f is not None], default=0)
    best = None
    for prefix, f in FLOORS.items():
        if (name == prefix or name.startswith(prefix + ".")) and (best is None or len(prefix) > len(best[0])):
            best = (prefix, f)
    return None if best is None else best[1]


def test_every_module_has_a_floor():
    missing = [modules()[n].rel for n in library_modules() if floor(n) is None]
    assert not missing, f"modules with no layer in FLOORS (add them): {missing}"


def test_no_upward_imports():
    bad = []
    for name in library_modules():
        if name == FACE:
            continue
        f = floor(name)
        for i in imports(name):
            if i.target in modules() and is_project(i.target) and i.target != name:
                g = floor(i.target)
                if f is not None and g is not None and g > f:
                    bad.append(f"{modules()[name].rel}:{i.line} (floor {f}) imports {i.target} (floor {g})")
    assert not bad, "upward imports:\n" + "\n".join(sorted(bad))


def test_imports_resolve_to_project_files():
    """Every `skillgeo.*`/`benchmarks.*` import names a module or package that exists (stale paths
    of a move fail here, not at the call)."""
    mods, bad = modules(), []
    for name, m in mods.items():
        for i in imports(name):
            if is_project(i.target) and i.target not in mods:
                bad.append(f"{m.rel}:{i.line}: {i.target}")
    assert not bad, "imports of modules that do not exist:\n" + "\n".join(bad)


_ALWAYS = {"__name__", "__file__", "__doc__", "__path__", "__spec__", "__loader__", "__package__", "__dict__",
           "__all__", "__version__"}


@functools.lru_cache(maxsize=None)
def defined_names(name: str) -> set[str] | None:
    """Names a project module defines at module level (None: it cannot be known statically,
    a star import or a module `__getattr__`)."""
    out = set(_ALWAYS)

    def visit(body):
        for n in body:
            if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                out.add(n.name)
            elif isinstance(n, (ast.Assign, ast.AnnAssign, ast.AugAssign, ast.For, ast.With)):
                for t in ast.walk(n):
                    if isinstance(t, ast.Name) and isinstance(t.ctx, ast.Store):
                        out.add(t.id)
            elif isinstance(n, ast.Import):
                out.update(a.asname or a.name.split(".")[0] for a in n.names)
            elif isinstance(n, ast.ImportFrom):
                if any(a.name == "*" for a in n.names):
                    raise LookupError
                out.update(a.asname or a.name for a in n.names)
            if isinstance(n, (ast.If, ast.Try, ast.With, ast.For, ast.While)):
                for field in ("body", "orelse", "finalbody"):
                    visit(getattr(n, field, []))
                for h in getattr(n, "handlers", []):
                    visit(h.body)

    try:
        visit(tree(name).body)
    except LookupError:
        return None
    return None if "__getattr__" in out else out


def test_imported_names_exist():
    """Every `from skillgeo.m import x` and every `m.x` read on a project module object names
    something m defines (or a submodule): a name moved or renamed by the refactor fails here,
    not when the line runs."""
    mods, bad = modules(), []
    for name, m in mods.items():
        uses = [(i.line, i.target, i.name) for i in imports(name)
                if i.name not in (None, "*") and is_project(i.target) and i.target in mods]
        uses += _PrivateUse(m, tree(name)).attrs
        for line, target, attr in uses:
            known = defined_names(target)
            if known is not None and attr not in known and f"{target}.{attr}" not in mods:
                bad.append(f"{m.rel}:{line}: {target}.{attr}")
    assert not bad, "names that their module does not define:\n" + "\n".join(sorted(set(bad)))


def test_no_name_shadows_a_module():
    """A package must not bind a submodule's name to something else (`skillgeo.manifold.fit`
    was the module and the function): `import skillgeo.p.m` would then give the function."""
    mods, bad = modules(), []
    for pkg, m in mods.items():
        if not m.is_pkg or not is_project(pkg):
            continue
        subs = {n.rpartition(".")[2] for n in mods if n.rpartition(".")[0] == pkg}
        known = defined_names(pkg) or set()
        as_module = {i.bound for i in imports(pkg) if i.name is None and i.target == f"{pkg}.{i.bound}"}
        bad += [f"{m.rel}: {pkg}.{s} is a module and a name" for s in sorted(subs & known - as_module)]
    assert not bad, "names shadowing modules:\n" + "\n".join(bad)


def test_floors():
    assert [floor(n) for n in ("skillgeo._jit", "skillgeo.status", "skillgeo.manifold.lsml", "skillgeo.sim",
                               "skillgeo.robots.nao", "skillgeo.experiments", "skillgeo.cli", "benchmarks.run")] \
        == [0, 0, 1, 2, 3, 4, 5, 6]
    assert floor("skillgeo.statusbar") is None and floor("skillgeo") == 2  # the face re-exports manifold/geodesics


# ---------------------------------------------------------------------------------------------
# (e) one status vocabulary


def _defining_module(cls_name: str, under: str) -> str | None:
    hits = [n for n in modules() if (n == under or n.startswith(under + "."))
            and any(isinstance(s, ast.ClassDef) and s.name == cls_name for s in tree(n).body)]
    return hits[0] if len(hits) == 1 else (None if not hits else pytest.fail(f"{cls_name} defined in {hits}"))


def _fields(cls) -> tuple[str, ...]:
    if dataclasses.is_dataclass(cls):
        return tuple(f.name for f in dataclasses.fields(cls))
    return tuple(getattr(cls, "_fields", ()))  # NamedTuple


@pytest.mark.parametrize("cls_name, where", RESULT_CLASSES, ids=[c for c, _ in RESULT_CLASSES])
def test_result_has_status(cls_name, where):
    if where == FACE:
        import skillgeo

        if not hasattr(skillgeo, cls_name):
            pytest.xfail(f"pending: skillgeo.{cls_name} does not exist")
        cls = getattr(skillgeo, cls_name)
    else:
        mod = _defining_module(cls_name, where)
        if mod is None:
            pytest.xfail(f"pending: no module under {where} defines {cls_name}")
        cls = getattr(importlib.import_module(mod), cls_name)
    assert "status" in _fields(cls), f"{cls.__module__}.{cls_name} has no `status` field: {_fields(cls)}"


def status_tables(root: ast.Module) -> list[tuple[int, str]]:
    """Assignments to a *STATUS* name of a dict {int: str} or a tuple/list of str (a code -> name table)."""
    out = []
    for node in ast.walk(root):
        if isinstance(node, ast.Assign):
            targets, value = node.targets, node.value
        elif isinstance(node, ast.AnnAssign) and node.value is not None:
            targets, value = [node.target], node.value
        else:
            continue
        names = [t.id if isinstance(t, ast.Name) else t.attr for t in targets if isinstance(t, (ast.Name, ast.Attribute))]
        if not any("STATUS" in n.upper() for n in names):
            continue

        def const(e, typ):
            if isinstance(e, ast.UnaryOp) and isinstance(e.op, ast.USub):
                e = e.operand
            return isinstance(e, ast.Constant) and isinstance(e.value, typ) and not isinstance(e.value, bool)

        if isinstance(value, ast.Dict) and value.keys and all(k is not None and const(k, int) for k in value.keys) \
                and any(const(v, str) for v in value.values):
            out.append((node.lineno, names[0]))
        elif isinstance(value, (ast.Tuple, ast.List)) and value.elts and all(const(v, str) for v in value.elts):
            out.append((node.lineno, names[0]))
    return out


def test_one_status_table():
    bad = [f"{m.rel}:{line}: {n}" for name, m in modules().items() if m.rel != STATUS_MODULE
           for line, n in status_tables(tree(name))]
    assert not bad, f"status tables outside {STATUS_MODULE} (use skillgeo.status.Status):\n" + "\n".join(bad)


def test_one_status_enum():
    bad = []
    for name, m in modules().items():
        if m.rel == STATUS_MODULE:
            continue
        for node in ast.walk(tree(name)):
            if isinstance(node, ast.ClassDef) and "status" in node.name.lower() and any(
                    (isinstance(b, ast.Attribute) and "Enum" in b.attr) or (isinstance(b, ast.Name) and "Enum" in b.id)
                    for b in node.bases):
                bad.append(f"{m.rel}:{node.lineno}: class {node.name}")
    assert not bad, f"status enums outside {STATUS_MODULE}:\n" + "\n".join(bad)


def test_status_table_finder_can_fail():
    src = "A_STATUS = {0: 'ok', 1: 'max_iter'}\nSTATUS_NAMES = ('ok', 'bad')\nstatus = 3\nOTHER = {0: 'x'}\n"
    assert [n for _, n in status_tables(ast.parse(src))] == ["A_STATUS", "STATUS_NAMES"]
