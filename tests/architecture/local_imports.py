"""Count the imports of project modules inside function bodies, and show each with its reason.

Run: ``python tests/architecture/local_imports.py`` (prints the count and every import with the
comment that says why it is local). A function-local import hides a dependency from a reader and
once hid import cycles here; the only ones left are lazy loads and Django's app-loading order, and
each carries a comment on its own line or the line above. tests/architecture/test_imports.py keeps
it so.
"""

import ast
import sys
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PROJECT = ("annotation", "qualification", "reward_models", "frontend", "config", "clipwise_client")
SOURCES = ("annotation", "qualification", "reward_models", "frontend", "config")


@dataclass(frozen=True)
class LocalImport:
    """One import statement inside a function body."""

    path: Path
    line: int
    module: str
    reason: str  # the comment on the line or above the group of imports; "" when there is none


def _module_of(node: ast.Import | ast.ImportFrom) -> str:
    if isinstance(node, ast.ImportFrom):
        return node.module or ""
    return node.names[0].name


def _reason(lines: list[str], lineno: int) -> str:
    """The comment on the import's line, or on the line above its group of imports."""
    same = lines[lineno - 1].partition("#")[2].strip()
    if same:
        return same
    k = lineno - 2
    while k >= 0 and lines[k].strip().startswith(("from ", "import ")):
        k -= 1
    above = lines[k].strip() if k >= 0 else ""
    return above.lstrip("# ").strip() if above.startswith("#") else ""


def local_imports(root: Path = ROOT) -> list[LocalImport]:
    """Every function-local import of a project module under the source packages."""
    found = []
    for package in SOURCES:
        for path in sorted((root / package).rglob("*.py")):
            if "migrations" in path.parts:
                continue
            text = path.read_text()
            lines = text.splitlines()
            seen = set()
            for func in ast.walk(ast.parse(text)):
                if not isinstance(func, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    continue
                for node in ast.walk(func):
                    if not isinstance(node, (ast.Import, ast.ImportFrom)) or node.lineno in seen:
                        continue
                    seen.add(node.lineno)
                    module = _module_of(node)
                    if module.split(".")[0] not in PROJECT:
                        continue
                    found.append(LocalImport(path.relative_to(root), node.lineno, module, _reason(lines, node.lineno)))
    return found


def main() -> int:
    """Print the count and each import; exit 1 when one has no reason."""
    found = local_imports()
    print(f"{len(found)} function-local imports of project modules")
    for imp in found:
        print(f"  {imp.path}:{imp.line}  {imp.module}  # {imp.reason or 'NO REASON GIVEN'}")
    return 1 if any(not imp.reason for imp in found) else 0


if __name__ == "__main__":
    sys.exit(main())
