"""The import graph of reach_jax, from its source (``ast``; nothing is imported or run).

    python docs/import_graph.py            # print the Mermaid graph of docs/architecture.md
    python docs/import_graph.py --write    # rewrite it there, between its two markers
    python docs/import_graph.py --check    # exit 1 if docs/architecture.md is stale, a cycle or a private name

Every ``import`` counts, the ones inside functions too: a lazy import hides a cycle from Python, not
from the design. ``tests/test_architecture.py`` runs the same checks.
"""

from __future__ import annotations

import ast
import pathlib
import sys

ROOT = pathlib.Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "reach_jax"
DOC = ROOT / "docs" / "architecture.md"
BEGIN, END = "<!-- import-graph:begin -->", "<!-- import-graph:end -->"

# the rooms of the graph: a subpackage is one node, the CLI's modules are one
GROUPS = {"reach_jax.balance": "balance", "reach_jax.humanoid": "humanoid", "reach_jax.bench": "bench",
          "reach_jax.cli": "cli", "reach_jax._cli_balance": "cli", "reach_jax._cli_humanoid": "cli",
          "reach_jax._cli_common": "cli", "reach_jax._cli_view": "cli", "reach_jax._util": "_util",
          "reach_jax.viewer": "viewer"}  # fmt: skip


def modules() -> dict[str, pathlib.Path]:
    """Dotted module name -> file, for every module of the package."""
    out = {}
    for p in sorted(PACKAGE.rglob("*.py")):
        parts = p.relative_to(ROOT).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = p
    return out


def _resolve(name: str, known) -> str | None:
    """The module a dotted import name lands in (``reach_jax.table.lookup_l0`` -> ``reach_jax.table``)."""
    while name:
        if name in known:
            return name
        name = name.rpartition(".")[0]
    return None


def imports(known=None) -> dict[str, set[str]]:
    """Module -> the package's modules it imports (module level and inside functions)."""
    known = known or modules()
    graph = {}
    for name, path in known.items():
        deps = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                targets = [f"{node.module}.{a.name}" for a in node.names]
            else:
                continue
            for t in targets:
                m = _resolve(t, known) if t.startswith("reach_jax") else None
                own = m not in (None, "reach_jax") and name.startswith(m + ".")  # a subpackage and its own modules
                if m and m != name and not own:
                    deps.add(m)
        graph[name] = deps
    return graph


def cycles(graph) -> list[list[str]]:
    """Every strongly connected set of more than one module (Tarjan), each sorted."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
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

    sys.setrecursionlimit(10_000)
    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def private_uses(known=None) -> list[str]:
    """``file: module._name`` for each private name of one module that another module reads.

    A private module (``reach_jax._util.mjx``, ``reach_jax._cli_balance``) may be imported inside the package:
    the underscore keeps it out of the public API, not out of the house.
    """
    known = known or modules()
    out = []
    for name, path in known.items():
        tree = ast.parse(path.read_text(), str(path))
        aliases = {}
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("reach_jax"):
                for a in node.names:
                    full = f"{node.module}.{a.name}"
                    if full in known:  # a module imported by name: its attributes are checked below
                        aliases[a.asname or a.name] = full
                    elif a.name.startswith("_"):
                        out.append(f"{path.relative_to(ROOT)}: {full}")
            elif isinstance(node, ast.Import):
                for a in node.names:
                    if a.name.startswith("reach_jax") and a.asname:
                        aliases[a.asname] = a.name
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__")
                    and isinstance(node.value, ast.Name) and node.value.id in aliases):  # fmt: skip
                target = f"{aliases[node.value.id]}.{node.attr}"
                if target not in known and aliases[node.value.id] != name:
                    out.append(f"{path.relative_to(ROOT)}: {target}")
    return sorted(set(out))


MJX_ROOMS = ("balance", "humanoid")
"""The rooms whose programs run MJX: they compile through ``_util.mjx.jit`` (the Cholesky factorisations and
triangular solves inline on the CPU, where jaxlib's batched LAPACK hung), never by a plain ``jax.jit``."""


def plain_jits(known=None) -> list[str]:
    """``file:line`` of each ``jax.jit`` (called, or as a decorator) in a module of :data:`MJX_ROOMS`."""
    known = known or modules()
    out = []
    for name, path in known.items():
        if room(name) not in MJX_ROOMS:
            continue
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if (isinstance(node, ast.Attribute) and node.attr == "jit" and isinstance(node.value, ast.Name)
                    and node.value.id == "jax"):  # fmt: skip
                out.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    return sorted(out)


def room(module: str) -> str:
    """The node ``module`` is drawn as: its subpackage or the CLI (:data:`GROUPS`), else its own name."""
    for prefix, group in GROUPS.items():
        if module == prefix or module.startswith(prefix + "."):
            return group
    return module.removeprefix("reach_jax.") if module != "reach_jax" else "reach_jax"


UTILITIES = ("errors", "status", "_util")
"""Modules every room may use (exceptions, statuses, validation, small linear algebra, devices, caches,
progress bars, the one MJX import): left out of the drawing, which would otherwise be mostly their edges."""


def mermaid(graph) -> str:
    """The graph of rooms: core modules, each subpackage and the CLI as one node, ``reach_jax`` the public
    API (what the others import from the package's top); the edges into :data:`UTILITIES` left out."""
    edges = set()
    for a, deps in graph.items():
        for b in deps:
            na, nb = room(a), room(b)
            if na != nb and na != "reach_jax" and nb not in UTILITIES:
                edges.add((na, nb))
    lines = ["```mermaid", "graph TD"]
    lines += [f"  {a} --> {b}" for a, b in sorted(edges)]
    lines.append("```")
    return "\n".join(lines)


def stale() -> bool:
    text = DOC.read_text()
    block = text.split(BEGIN, 1)[1].split(END, 1)[0].strip() if BEGIN in text and END in text else ""
    return block != mermaid(imports())


def write() -> None:
    text = DOC.read_text()
    head, rest = text.split(BEGIN, 1)
    tail = rest.split(END, 1)[1]
    DOC.write_text(f"{head}{BEGIN}\n{mermaid(imports())}\n{END}{tail}")


def main(argv) -> int:
    graph = imports()
    if "--write" in argv:
        write()
        return 0
    if "--check" in argv:
        problems = [f"import cycle: {' <-> '.join(c)}" for c in cycles(graph)]
        problems += [f"private name used outside its module: {p}" for p in private_uses()]
        problems += [f"plain jax.jit in an MJX room (use _util.mjx.jit): {p}" for p in plain_jits()]
        problems += ["docs/architecture.md: the import graph is stale (python docs/import_graph.py --write)"] * stale()
        print("\n".join(problems) or "ok")
        return 1 if problems else 0
    print(mermaid(graph))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
