"""The import graph between ``cml``'s subpackages, and the layering rules it must keep.

``python -m cml.import_graph [--root PATH]`` reads every ``.py`` file under the package folder with :mod:`ast`
(nothing of the checked code is imported), prints which subpackage imports which, with the third-party packages
each one uses, and exits 1 when a rule is broken:

- no cycle between subpackages (a subpackage's own modules are one node; ``cml.robot`` and ``cml.robot.sim`` are
  two), and no cycle between modules;
- nothing under ``cml/robot`` imports ``torch`` (or ``torchvision``) itself: robot code runs through onnxruntime;
- nothing under ``cml/classic`` imports ``cml.train`` or ``cml.models``: the classic baselines stand alone.

A node of the subpackage graph is a package (``cml.train``) or a module directly in the root package
(``cml.metrics``). Every import statement counts, function-level ones included, except those under
``if TYPE_CHECKING:`` (they never run). ``from cml.train import checkpoint`` is an import of the module
``cml.train.checkpoint`` when that file exists, else of the package ``cml.train``.
"""

from __future__ import annotations

import argparse
import ast
import sys
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["Graph", "Violation", "build_graph", "check", "main", "render"]

#: Third-party top-level names that mean "imports torch".
TORCH_NAMES = frozenset({"torch", "torchvision"})


@dataclass(frozen=True)
class Violation:
    """A broken rule: ``rule`` (``"cycle"``, ``"robot-torch"``, ``"classic-layering"``) and what breaks it."""

    rule: str
    detail: str

    def __str__(self) -> str:
        return f"{self.rule}: {self.detail}"


@dataclass
class Graph:
    """Imports found under one package folder.

    Attributes:
        root: the package folder.
        package: the root package name (the folder's name, e.g. ``cml``).
        modules: module name -> path of its file.
        internal: module -> the package's modules it imports, with the line numbers of the imports.
        external: module -> top-level third-party names it imports, with line numbers.
    """

    root: Path
    package: str
    modules: dict[str, Path] = field(default_factory=dict)
    internal: dict[str, dict[str, list[int]]] = field(default_factory=dict)
    external: dict[str, dict[str, list[int]]] = field(default_factory=dict)

    def group(self, module: str) -> str:
        """The subpackage node a module belongs to: its package, or itself for a module in the root package."""
        path = self.modules[module]
        if path.name == "__init__.py":
            return module
        parent = module.rsplit(".", 1)[0]
        return module if parent == self.package else parent

    def where(self, module: str, lines: Sequence[int]) -> str:
        """``path/of/module.py:line, line`` relative to the folder above the package."""
        return f"{self.modules[module].relative_to(self.root.parent)}:{', '.join(map(str, lines))}"

    def group_edges(self) -> dict[str, dict[str, int]]:
        """Subpackage -> imported subpackage -> number of module-level import edges (self-imports left out)."""
        edges: dict[str, dict[str, int]] = {}
        for mod, targets in self.internal.items():
            src = self.group(mod)
            edges.setdefault(src, {})
            for target in targets:
                dst = self.group(target)
                if dst != src:
                    edges[src][dst] = edges[src].get(dst, 0) + 1
        return edges


def _in_package(root: Path, path: Path) -> bool:
    """Whether every folder from ``root`` down to ``path``'s has an ``__init__.py`` (so the file is a module)."""
    folder = path.parent
    while (folder / "__init__.py").is_file():
        if folder == root:
            return True
        folder = folder.parent
    return False


def _module_name(root: Path, path: Path) -> str:
    rel = path.relative_to(root.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


class _ImportVisitor(ast.NodeVisitor):
    """Collects ``(module name, level, imported names, line)`` of every import outside ``if TYPE_CHECKING:``."""

    def __init__(self) -> None:
        self.found: list[tuple[str, int, list[str], int]] = []

    def visit_If(self, node: ast.If) -> None:
        test = node.test
        if (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
            isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
        ):
            for child in node.orelse:
                self.visit(child)
            return
        self.generic_visit(node)

    def visit_Import(self, node: ast.Import) -> None:
        for alias in node.names:
            self.found.append((alias.name, 0, [], node.lineno))

    def visit_ImportFrom(self, node: ast.ImportFrom) -> None:
        self.found.append((node.module or "", node.level, [a.name for a in node.names], node.lineno))


def _resolve(graph: Graph, importer: str, module: str, level: int, names: list[str]) -> list[str]:
    """Absolute names an import statement of ``importer`` refers to (submodules when they exist)."""
    if level:
        is_pkg = graph.modules[importer].name == "__init__.py"
        base = importer.split(".")
        base = base if is_pkg else base[:-1]
        base = base[: len(base) - (level - 1)] if level > 1 else base
        module = ".".join([*base, module] if module else base)
    if not names:
        return [module]
    out = []
    for name in names:
        sub = f"{module}.{name}"
        out.append(sub if sub in graph.modules else module)
    return out


def build_graph(root: Path) -> Graph:
    """Parse every ``.py`` file under the package folder ``root`` (e.g. ``.../cml``) into a :class:`Graph`.

    Raises:
        FileNotFoundError: when ``root`` has no ``__init__.py``; SyntaxError: for a file that does not parse.
    """
    root = root.resolve()
    if not (root / "__init__.py").is_file():
        raise FileNotFoundError(f"import_graph: {root} is not a package (no __init__.py)")
    graph = Graph(root=root, package=root.name)
    for path in sorted(p for p in root.rglob("*.py") if _in_package(root, p)):
        graph.modules[_module_name(root, path)] = path
    for mod, path in graph.modules.items():
        visitor = _ImportVisitor()
        visitor.visit(ast.parse(path.read_text(encoding="utf-8"), filename=str(path)))
        internal = graph.internal.setdefault(mod, {})
        external = graph.external.setdefault(mod, {})
        for module, level, names, line in visitor.found:
            for target in _resolve(graph, mod, module, level, names):
                top = target.split(".")[0]
                if top == graph.package:
                    known = target
                    while known not in graph.modules and "." in known:
                        known = known.rsplit(".", 1)[0]  # an attribute or a module that does not exist
                    if known != mod:
                        internal.setdefault(known, []).append(line)
                elif top and top not in sys.stdlib_module_names and top != "__future__":
                    external.setdefault(top, []).append(line)
    return graph


def _cycles(nodes: Iterable[str], edges: Mapping[str, Iterable[str]]) -> list[list[str]]:
    """Strongly connected components with more than one node (Tarjan), each sorted; sorted list."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []
    counter = 0

    def strongconnect(v: str) -> None:
        nonlocal counter
        index[v] = low[v] = counter
        counter += 1
        stack.append(v)
        on_stack.add(v)
        for w in edges.get(v, ()):
            if w not in index:
                strongconnect(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(nodes):
        if v not in index:
            strongconnect(v)
    return sorted(out)


def _under(module: str, package: str) -> bool:
    return module == package or module.startswith(package + ".")


def check(graph: Graph) -> list[Violation]:
    """Every broken rule of the module docstring, in a stable order."""
    pkg = graph.package
    out: list[Violation] = []
    groups = graph.group_edges()
    for comp in _cycles(groups, groups):
        out.append(Violation("cycle", "between subpackages " + " <-> ".join(comp)))
    for comp in _cycles(graph.modules, graph.internal):
        out.append(Violation("cycle", "between modules " + " <-> ".join(comp)))
    for mod in sorted(graph.modules):
        if _under(mod, f"{pkg}.robot"):
            for name in sorted(TORCH_NAMES & set(graph.external[mod])):
                where = graph.where(mod, graph.external[mod][name])
                out.append(Violation("robot-torch", f"{mod} ({where}) imports {name}"))
        if _under(mod, f"{pkg}.classic"):
            for target, lines in sorted(graph.internal[mod].items()):
                if _under(target, f"{pkg}.train") or _under(target, f"{pkg}.models"):
                    out.append(Violation("classic-layering", f"{mod} ({graph.where(mod, lines)}) imports {target}"))
    return out


def render(graph: Graph, violations: Sequence[Violation]) -> str:
    """The printed report: one line per subpackage (what it imports inside the package, and outside), then
    the rules."""
    groups = graph.group_edges()
    members: dict[str, int] = {}
    external: dict[str, set[str]] = {}
    for mod in graph.modules:
        g = graph.group(mod)
        members[g] = members.get(g, 0) + 1
        external.setdefault(g, set()).update(graph.external[mod])
    lines = [f"{graph.package} import graph: {len(graph.modules)} modules in {len(members)} subpackages and "
             f"top-level modules (-> imports inside {graph.package}; [third-party])", ""]  # fmt: skip
    width = max(len(g) for g in members)
    for g in sorted(members):
        inside = ", ".join(sorted(groups.get(g, {}))) or "-"
        outside = ", ".join(sorted(external[g])) or "-"
        count = f"{members[g]} module{'s' if members[g] != 1 else ''}"
        lines.append(f"{g:<{width}}  {count:>10} -> {inside}  [{outside}]")
    lines.append("")
    rules = {
        "cycle": "no cycle between subpackages or modules",
        "robot-torch": f"nothing under {graph.package}/robot imports torch",
        "classic-layering": f"nothing under {graph.package}/classic imports {graph.package}.train or "
        f"{graph.package}.models",
    }
    for rule, text in rules.items():
        broken = [v for v in violations if v.rule == rule]
        lines.append(f"{'FAIL' if broken else 'ok  '}  {text}")
        lines += [f"      {v.detail}" for v in broken]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Print the graph and the rules; 0 when every rule holds, 1 otherwise."""
    parser = argparse.ArgumentParser(prog="python -m cml.import_graph", description=__doc__.split("\n")[0])
    parser.add_argument("--root", type=Path, default=Path(__file__).resolve().parent,
                        help="package folder to check (default: this cml)")  # fmt: skip
    args = parser.parse_args(argv)
    graph = build_graph(args.root)
    violations = check(graph)
    print(render(graph, violations))
    return 1 if violations else 0


if __name__ == "__main__":
    raise SystemExit(main())
