"""The import graph of hcrl_torchrl, read from the code: every edge between the package's modules.

    python tools/import_graph.py            # print the generated block
    python tools/import_graph.py --write    # rewrite it in docs/architecture.md (between the markers)
    python tools/import_graph.py --check    # exit 1 when docs/architecture.md's block is not the code's

An edge ``a -> b`` means module ``a`` imports module ``b`` (at module level or inside a function: a lazy import
is still a dependency). ``from . import x`` counts as importing the submodule ``x`` when it is one, else the
package. Modules are named relative to the package (``training.agents``); a package's ``__init__`` is the
package's name. tests/test_docs.py runs ``--check``'s comparison, so the drawing cannot drift from the code.
"""

from __future__ import annotations

import argparse
import ast
import sys
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "hcrl_torchrl"
DOC = ROOT / "docs" / "architecture.md"
BEGIN, END = "<!-- import-graph begin -->", "<!-- import-graph end -->"


def _module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def modules(root: Path = ROOT / PACKAGE) -> dict[str, Path]:
    """Every module of the package, by dotted name relative to it ('' is the package itself)."""
    return {_module_name(p, root): p for p in sorted(root.rglob("*.py"))}


def _resolve(name: str, known: set[str]) -> str | None:
    """The longest known module that ``name`` (relative to the package) is or lies in."""
    parts = name.split(".") if name else []
    while parts:
        candidate = ".".join(parts)
        if candidate in known:
            return candidate
        parts.pop()
    return "" if "" in known else None


def edges(root: Path = ROOT / PACKAGE) -> dict[str, set[str]]:
    """``{module: {modules it imports}}`` within the package (self-imports left out)."""
    found = modules(root)
    known = set(found)
    graph: dict[str, set[str]] = defaultdict(set)
    for name, path in found.items():
        is_package = path.name == "__init__.py"
        base = name.split(".") if name else []
        if not is_package:
            base = base[:-1]
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [a.name[len(PACKAGE) + 1:] if a.name != PACKAGE else "" for a in node.names
                           if a.name == PACKAGE or a.name.startswith(PACKAGE + ".")]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    anchor = base[:len(base) - (node.level - 1)] if node.level > 1 else base
                    prefix = ".".join(anchor + ([node.module] if node.module else []))
                elif node.module and (node.module == PACKAGE or node.module.startswith(PACKAGE + ".")):
                    prefix = node.module[len(PACKAGE) + 1:] if node.module != PACKAGE else ""
                else:
                    continue
                for alias in node.names:  # `from .pkg import mod` imports the submodule mod when there is one
                    sub = f"{prefix}.{alias.name}" if prefix else alias.name
                    targets.append(sub if sub in known else prefix)
            for target in targets:
                resolved = _resolve(target, known)
                if resolved is not None and resolved != name:
                    graph[name].add(resolved)
        graph.setdefault(name, set())
    return dict(graph)


def _label(name: str) -> str:
    return f"{PACKAGE}" if name == "" else name


def collapsed(graph: dict[str, set[str]]) -> dict[str, set[str]]:
    """The same graph between the top-level modules and the subpackages (a subpackage is one node)."""
    top = lambda name: name.split(".")[0] if name else PACKAGE  # noqa: E731
    out: dict[str, set[str]] = defaultdict(set)
    for name, targets in graph.items():
        out[top(name)].update(top(t) for t in targets if top(t) != top(name))
    return dict(out)


def render(graph: dict[str, set[str]]) -> str:
    """The generated markdown block: the subpackage-level picture (mermaid), then one line per module with what
    it imports."""
    small = collapsed(graph)
    lines = [BEGIN, "", "```mermaid", "graph LR"]
    for name in sorted(small):
        lines += [f"  {name} --> {target}" for target in sorted(small[name])]
    lines += ["```", "", "| module | imports (within hcrl_torchrl) |", "|---|---|"]
    for name in sorted(graph, key=lambda n: (n.count("."), n.split(".")[0], n)):
        imports = ", ".join(f"`{_label(t)}`" for t in sorted(graph[name])) or "(torch, numpy, ... only)"
        lines.append(f"| `{_label(name)}` | {imports} |")
    count = sum(len(v) for v in graph.values())
    lines += ["", f"{len(graph)} modules, {count} import edges (generated by `python tools/import_graph.py --write`).",
              "", END]
    return "\n".join(lines)


def current_block(text: str) -> str:
    if BEGIN not in text or END not in text:
        raise ValueError(f"{DOC} has no generated block ({BEGIN} ... {END})")
    start, end = text.index(BEGIN), text.index(END) + len(END)
    return text[start:end]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", action="store_true")
    parser.add_argument("--check", action="store_true")
    args = parser.parse_args()
    block = render(edges())
    if not (args.write or args.check):
        print(block)
        return 0
    text = DOC.read_text()
    if args.check:
        same = current_block(text) == block
        print("docs/architecture.md's import graph is the code's" if same else
              "docs/architecture.md's import graph differs from the code: run python tools/import_graph.py --write")
        return 0 if same else 1
    DOC.write_text(text.replace(current_block(text), block))
    return 0


if __name__ == "__main__":
    sys.exit(main())
